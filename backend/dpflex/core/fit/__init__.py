"""Thermal models fitted from thermostat telemetry (``docs/model.md``, ``docs/formats.md``).

:mod:`.telemetry` (the samples and their weather), :mod:`.thermal_fit` (the fit and its
report), :mod:`.synthetic` (telemetry simulated from known parameters, for tests and the
bench).
"""
