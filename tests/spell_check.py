"""Compressor protection checked on an export: every spell in buildings.csv lasts at least
its unit's minimum.

Written from the export format alone (docs/formats.md, buildings.csv: ``timestamp, step,
building_id, hvac_on, temp_indoor_c``, one row per building per step), not through the product's
spell code, so a test built on it fails for any run whose schedule breaks a minimum.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class ShortSpell:
    """A spell of ``building_id`` in state ``on`` from step ``first_step``, ``steps`` long,
    shorter than its minimum ``minimum_minutes``."""

    building_id: str
    on: bool
    first_step: int
    steps: int
    minimum_minutes: float


def _per_building(value: float | Mapping[str, float], bid: str) -> float:
    return float(value) if isinstance(value, int | float) else float(value[bid])


def spells_by_building(buildings_csv: str) -> dict[str, list[tuple[int, int, bool]]]:
    """Each building's spells as (first step, length [steps], ON?), in step order."""
    states: dict[str, dict[int, int]] = {}
    for rec in csv.DictReader(io.StringIO(buildings_csv)):
        states.setdefault(rec["building_id"], {})[int(rec["step"])] = int(rec["hvac_on"])
    out: dict[str, list[tuple[int, int, bool]]] = {}
    for bid, by_step in states.items():
        steps = sorted(by_step)
        assert steps == list(range(len(steps))), f"{bid}: steps are not 0..K-1"
        spells: list[tuple[int, int, bool]] = []
        for k in steps:
            on = by_step[k] == 1
            if spells and spells[-1][2] == on:
                first, length, _ = spells[-1]
                spells[-1] = (first, length + 1, on)
            else:
                spells.append((k, 1, on))
        out[bid] = spells
    return out


def short_spells(
    buildings_csv: str,
    *,
    t_step_min: float,
    min_on_minutes: float | Mapping[str, float],
    min_off_minutes: float | Mapping[str, float],
    initial: Mapping[str, tuple[bool, float]] | None = None,
) -> list[ShortSpell]:
    """The spells of the export shorter than their minimum.

    The last spell of each building is not judged (the run's end cut it). The first is
    judged only when ``initial`` gives the building's state and minutes in it before the
    run (building_id -> (ON?, minutes)); the spell then lasted those minutes more, or is a
    new spell if the state differs.
    """
    found: list[ShortSpell] = []
    for bid, spells in spells_by_building(buildings_csv).items():
        for i, (first, steps, on) in enumerate(spells):
            if i == len(spells) - 1:
                continue  # still running when the run ended
            minutes = steps * t_step_min
            if i == 0:
                if initial is None or bid not in initial:
                    continue  # began before the run, for an unknown time
                was_on, before_min = initial[bid]
                if was_on == on:
                    minutes += before_min
            need = _per_building(min_on_minutes if on else min_off_minutes, bid)
            if minutes < need - 1e-6:
                found.append(ShortSpell(bid, on, first, steps, need))
    return found


def minimum_steps(minimum_minutes: float, t_step_min: float) -> int:
    """ceil(minimum / step): the steps a spell of a held decision must last."""
    return math.ceil(minimum_minutes / t_step_min - 1e-9)


def starts_over_limit(
    buildings_csv: str,
    *,
    t_step_min: float,
    max_starts_per_hour: float | Mapping[str, float],
    initially_on: Mapping[str, bool] | None = None,
) -> list[tuple[str, int, int]]:
    """Every start (OFF to ON; the first step against ``initially_on``, OFF where not
    given) after which the building has started more than its maximum within 60 minutes:
    (building_id, step, starts in the 60 minutes up to and including it)."""
    out: list[tuple[str, int, int]] = []
    for bid, spells in spells_by_building(buildings_csv).items():
        allowed = math.floor(_per_building(max_starts_per_hour, bid) + 1e-9)
        before = bool(initially_on.get(bid, False)) if initially_on else False
        starts = [first for i, (first, _, on) in enumerate(spells)
                  if on and (i > 0 or not before)]
        for j, k in enumerate(starts):
            within = [s for s in starts[: j + 1] if (k - s) * t_step_min < 60.0 - 1e-6]
            if len(within) > allowed:
                out.append((bid, k, len(within)))
    return out
