"""The commands a plant has heard (docs/live.md, Deciding step k): one per unit and step,
``{command_id, building_id, hvac_on, valid_from, valid_until}``, and the one that holds a
unit over a step. A unit holds the command issued last among those valid over the whole
step; with none, it runs its own thermostat."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
import numpy.typing as npt

Int8Array = npt.NDArray[np.int8]
BoolArray = npt.NDArray[np.bool_]


def parse_instant(text: str) -> datetime:
    """An ISO 8601 instant with a UTC offset (``Z`` for UTC) as an aware datetime."""
    instant = datetime.fromisoformat(text)
    if instant.tzinfo is None:
        raise ValueError(f"instant without a UTC offset: {text!r}")
    return instant


@dataclass(frozen=True)
class Command:
    """One unit's command: hold ``hvac_on`` (0/1) from ``valid_from`` until ``valid_until``
    (session time, UTC)."""

    command_id: str
    building_id: str
    hvac_on: int
    valid_from: datetime
    valid_until: datetime

    @classmethod
    def from_json(cls, item: Mapping[str, Any]) -> Command:
        return cls(str(item["command_id"]), str(item["building_id"]), int(item["hvac_on"]),
                   parse_instant(str(item["valid_from"])), parse_instant(str(item["valid_until"])))


class CommandBook:
    """Every command heard, per building; a repeated ``command_id`` is heard once."""

    def __init__(self, building_ids: Iterable[str]) -> None:
        self.index = {b: i for i, b in enumerate(building_ids)}
        self.by_unit: list[dict[datetime, Command]] = [{} for _ in self.index]
        self.seen: set[str] = set()
        self.unknown = 0  # commands naming a building the plant does not have

    def add(self, commands: Iterable[Command]) -> int:
        """Record ``commands``; how many were new."""
        new = 0
        for c in commands:
            if c.command_id in self.seen:
                continue
            i = self.index.get(c.building_id)
            if i is None:
                self.unknown += 1
                continue
            self.seen.add(c.command_id)
            self.by_unit[i][c.valid_from] = c
            new += 1
        return new

    def valid_over(self, start: datetime, end: datetime) -> tuple[Int8Array, BoolArray]:
        """The state each unit is commanded to hold over [start, end), and which units have
        such a command (valid from at or before ``start`` until at or after ``end``; of
        several, the one valid from the latest instant)."""
        n = len(self.by_unit)
        hvac_on = np.zeros(n, dtype=np.int8)
        commanded = np.zeros(n, dtype=bool)
        for i, unit in enumerate(self.by_unit):
            best: Command | None = None
            for c in unit.values():
                if c.valid_from <= start and c.valid_until >= end and (
                        best is None or c.valid_from > best.valid_from):
                    best = c
            if best is not None:
                hvac_on[i] = best.hvac_on
                commanded[i] = True
        return hvac_on, commanded

    def forget_before(self, instant: datetime) -> None:
        """Drop the commands that expired before ``instant`` (they can hold no later
        step)."""
        for unit in self.by_unit:
            for key in [k for k, c in unit.items() if c.valid_until < instant]:
                del unit[key]
