"""Faults a real fleet's telemetry has, injected on purpose and seeded (the same seed gives
the same faults): building readings dropped, every post delayed, posts sent twice, a
step's telemetry split into posts sent in a random order (with the step before's readings
sent again after them), and a meter that falls silent."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class FaultSpec:
    """What goes wrong with the plant's telemetry.

    Attributes
    ----------
    drop_rate : probability that one building's reading of one step is never sent [-]
    delay_s : how long every telemetry post waits after the instant it is valid at
        [s, wall clock]
    duplicate_rate : probability that a post is sent a second time, unchanged [-]
    seed : of the faults' random draws (None: fresh entropy)
    shuffle : each step's telemetry goes out as several posts (the meter's row alone, the
        readings in chunks) in a random order, followed by the readings of the step before
        sent again (out of order: older than those already sent)
    meter_silent_from : the meter's rows valid at t_k for k >= this step are never sent
        [step] (None: the meter always reports)
    """

    drop_rate: float = 0.0
    delay_s: float = 0.0
    duplicate_rate: float = 0.0
    seed: int | None = None
    shuffle: bool = False
    meter_silent_from: int | None = None

    def __post_init__(self) -> None:
        for name in ("drop_rate", "duplicate_rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise ValueError(f"delay_s must be a finite number >= 0, got {self.delay_s!r}")
        if self.meter_silent_from is not None and self.meter_silent_from < 0:
            raise ValueError(f"meter_silent_from must be a step >= 0, got "
                             f"{self.meter_silent_from!r}")

    @property
    def none(self) -> bool:
        """True when nothing is injected."""
        return (self.drop_rate == 0.0 and self.delay_s == 0.0 and self.duplicate_rate == 0.0
                and not self.shuffle and self.meter_silent_from is None)

    def meter_sent(self, k: int) -> bool:
        """Whether the meter's row valid at t_k is sent."""
        return self.meter_silent_from is None or k < self.meter_silent_from


class FaultInjector:
    """The draws of a :class:`FaultSpec`, in the order the plant asks for them: per step,
    first which readings are dropped, then whether the post is duplicated, then (shuffling)
    the order of each copy's posts."""

    def __init__(self, spec: FaultSpec) -> None:
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)

    def dropped(self, n: int) -> BoolArray:
        """(n,) True for each reading of this step that is never sent."""
        if self.spec.drop_rate == 0.0:
            return np.zeros(n, dtype=bool)
        return np.asarray(self.rng.random(n) < self.spec.drop_rate, dtype=bool)

    def duplicated(self) -> bool:
        """Whether this step's post is sent twice."""
        if self.spec.duplicate_rate == 0.0:
            return False
        return bool(self.rng.random() < self.spec.duplicate_rate)

    def order(self, n: int) -> list[int]:
        """The order in which this step's ``n`` posts go out (shuffling; else as made)."""
        if not self.spec.shuffle:
            return list(range(n))
        return [int(i) for i in self.rng.permutation(n)]
