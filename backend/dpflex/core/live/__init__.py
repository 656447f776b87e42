"""Live dispatch at core level (docs/live.md): the closed loop one step at a time, the
session clock, unit state from telemetry, command ids and the session's noise draws."""
