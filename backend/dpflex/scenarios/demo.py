"""The paper's case (Dong et al., ORNL) on measured data: 100 buildings, 10-min steps,
432 steps (3 July days), epsilon = 0.1.

Weather: Greensboro NC TMY3 (``pvlib/data/723170TYA.CSV``), July 10–12 of the typical year
(a hot spell: nights stay above 22 °C, so the fleet cools around the clock; July 1–3 of
this file peak at 22 °C and would leave the fleet drifting cold).
PV: measured SERF east AC power (``pvanalytics/data/serf_east_15min_ac_power.csv``),
2016-07-10..12, aligned by local clock time of day, 3 kW peak per building (see
:mod:`dpflex.scenarios.measured` for every transformation).

Sensitivity: the Laplace mechanism protects one household's PV. Changing (or removing)
one household changes the aggregate ``pv_kw`` in a step by at most that household's
output, and no household ever produces more than its array's peak, because the per-unit
shape is divided by its maximum over the whole source file and multiplied by
``DEMO_PV_PEAK_PER_BUILDING_KW``. Hence ``sensitivity_kw = DEMO_PV_PEAK_PER_BUILDING_KW``.
"""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass

from dpflex.core.fleet import Fleet
from dpflex.core.profile import Profile
from dpflex.scenarios.measured import MeasuredProfile, measured_profile

DEMO_N_BUILDINGS = 100
DEMO_T_STEP_MIN = 10
DEMO_DAYS = 3
DEMO_START = "07-10"
DEMO_WEATHER_SITE = "greensboro"
DEMO_PV_SOURCE = "serf_east"
#: Privacy parameter per step (the paper) [-].
DEMO_EPSILON = 0.1
DEMO_FLEET_SEED = 2018
#: Relative half-width of the fleet's uniform draws around typical values [-].
DEMO_FLEET_SPREAD = 0.10
#: None: the noise comes from the vetted, unseeded sampler (docs/privacy.md).
DEMO_NOISE_SEED: int | None = None
#: Peak output of one building's PV array [kW].
DEMO_PV_PEAK_PER_BUILDING_KW = 3.0


@dataclass(frozen=True)
class DemoScenario:
    """The demo inputs.

    Attributes
    ----------
    fleet : the buildings
    profile : PV and weather, one entry per step
    epsilon : privacy parameter per step [-]
    sensitivity_kw : ΔQ, the most one household can change the aggregate PV in a step [kW]
    manifest : JSON-serialisable provenance (profile manifest, fleet, privacy, sensitivity)
    """

    fleet: Fleet
    profile: Profile
    epsilon: float
    sensitivity_kw: float
    manifest: dict[str, object]


@functools.lru_cache(maxsize=1)
def _demo_profile() -> MeasuredProfile:
    """The demo profile, built once per process (reading the TMY file takes time)."""
    return measured_profile(
        weather_site=DEMO_WEATHER_SITE,
        pv_source=DEMO_PV_SOURCE,
        start=DEMO_START,
        days=DEMO_DAYS,
        t_step_min=DEMO_T_STEP_MIN,
        n_buildings=DEMO_N_BUILDINGS,
        pv_peak_per_building_kw=DEMO_PV_PEAK_PER_BUILDING_KW,
    )


def demo_profile() -> MeasuredProfile:
    """The demo's measured profile (cached; the manifest is a fresh copy)."""
    cached = _demo_profile()
    return MeasuredProfile(
        cached.profile, copy.deepcopy(cached.manifest), cached.pv_peak_per_building_kw
    )


def demo_scenario() -> DemoScenario:
    """The paper's case: 100 buildings, 432 steps of 10 min, epsilon 0.1, ΔQ = 3 kW."""
    from dpflex.core.fleet_gen import generate_fleet

    measured = demo_profile()
    fleet = generate_fleet(DEMO_N_BUILDINGS, seed=DEMO_FLEET_SEED, spread=DEMO_FLEET_SPREAD)
    sensitivity_kw = DEMO_PV_PEAK_PER_BUILDING_KW
    manifest: dict[str, object] = {
        "kind": "dpflex.demo_scenario",
        "version": 1,
        "case": "Dong et al. (ORNL): 100 buildings, 10-min steps, 432 steps (3 days), "
        "epsilon = 0.1",
        "fleet": {
            "generator": "dpflex.core.fleet_gen.generate_fleet",
            "n_buildings": DEMO_N_BUILDINGS,
            "seed": DEMO_FLEET_SEED,
            "spread": DEMO_FLEET_SPREAD,
        },
        "privacy": {
            "mechanism": "Laplace, i.i.d. per step",
            "epsilon_per_step": DEMO_EPSILON,
            "sensitivity_kw": sensitivity_kw,
            "laplace_scale_kw": sensitivity_kw / DEMO_EPSILON,
            "noise_seed": DEMO_NOISE_SEED,
            "noise_seed_meaning": "None: unseeded vetted sampler (not reproducible by design)",
        },
        "sensitivity": {
            "value_kw": sensitivity_kw,
            "definition": "the most one household can change the aggregate PV (pv_kw) in one step",
            "reasoning": "pv_kw is the sum over buildings of one array each; every array "
            "follows the measured per-unit shape, which is divided by its maximum over the "
            "whole source file (so it never exceeds 1) and multiplied by "
            f"pv_peak_per_building_kw = {DEMO_PV_PEAK_PER_BUILDING_KW:g} kW; step means "
            "cannot exceed that peak either. Adding, removing or changing one household "
            f"therefore changes pv_kw by at most {DEMO_PV_PEAK_PER_BUILDING_KW:g} kW in any "
            "step: ΔQ = pv_peak_per_building_kw.",
            "public": True,
        },
        "profile": measured.manifest,
    }
    return DemoScenario(
        fleet=fleet,
        profile=measured.profile,
        epsilon=DEMO_EPSILON,
        sensitivity_kw=sensitivity_kw,
        manifest=manifest,
    )
