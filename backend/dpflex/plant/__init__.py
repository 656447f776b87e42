"""A simulated plant for live sessions (docs/live.md): the buildings of a fleet CSV under
the measured weather of a profile CSV, talking to the API as a real fleet would.

``model``: each building's 1R1C zero-order-hold step (:mod:`dpflex.core.thermal`);
``thermostat``: the deadband fallback of a unit whose command expired; ``commands``: the
commands heard and the one valid over a step; ``faults``: seeded dropped, delayed and
duplicated telemetry; ``client``: the three live routes the plant calls; ``runner``: the
loop of ``dpflex plant``. The package imports the core and io only (pyproject.toml,
import-linter): it is a client of the API, never a part of the server.
"""
