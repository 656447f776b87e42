"""Compressor protection: minimum on and off times, and the spell each unit is in.

A spell is an unbroken run of steps in one state (ON or OFF). A unit whose current spell
is shorter than the minimum for its state is *locked*: it keeps its state this step. The
limits are hard (every controller obeys them); comfort stays soft, so a unit locked OFF
while too hot stays OFF and the violation is reported as caused by the lock
(docs/model.md, "Compressor protection").

Decisions are held for whole steps, so a minimum that is not a multiple of the step length
rounds up: a spell started inside the run may end after ceil(minimum / step) steps (15 min
at 10-min steps: 2 steps, 20 min). The spell a unit carries into the run
(``spell_initial_minutes``) counts in minutes, so a unit 5 minutes into an OFF spell with
a 15-minute minimum is locked for one 10-minute step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .errors import InvalidParameterError
from .fleet import Fleet

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Largest minimum on or off time a fleet or an organisation may set [min].
MAX_MIN_SPELL_MINUTES = 240.0
#: Smallest and largest maximum of starts per hour a fleet or an organisation may set
#: [1/h].
MIN_STARTS_PER_HOUR = 1.0
MAX_STARTS_PER_HOUR = 60.0
#: The window a maximum of starts per hour counts in [min].
START_WINDOW_MINUTES = 60.0

_EPS_MIN = 1e-6  # minutes: step lengths in hours do not add up exactly in floating point


def step_minutes(t_step_h: float) -> float:
    """Step length [min]."""
    return float(t_step_h) * 60.0


def minimum_steps(minimum_minutes: npt.ArrayLike, t_step_h: float) -> npt.NDArray[np.int64]:
    """Steps a spell started inside the run must last: ceil(minimum / step) [steps]."""
    ratio = np.asarray(minimum_minutes, dtype=np.float64) / step_minutes(t_step_h)
    return np.ceil(ratio - _EPS_MIN).astype(np.int64)


@dataclass(frozen=True)
class CompressorDefaults:
    """An organisation's compressor defaults (None: none set): minimum on and off time
    [min] and the most starts per hour [1/h] of a unit whose fleet row gives none."""

    min_on_minutes: float | None = None
    min_off_minutes: float | None = None
    max_starts_per_hour: float | None = None

    def __post_init__(self) -> None:
        for name in ("min_on_minutes", "min_off_minutes"):
            value = getattr(self, name)
            if value is not None and not (_is_number(value)
                                          and 0.0 <= value <= MAX_MIN_SPELL_MINUTES):
                raise InvalidParameterError(
                    name, f"must be a number of minutes in [0, {MAX_MIN_SPELL_MINUTES:g}] or "
                    f"none, got {value!r}")
        value = self.max_starts_per_hour
        if value is not None and not (_is_number(value)
                                      and MIN_STARTS_PER_HOUR <= value <= MAX_STARTS_PER_HOUR):
            raise InvalidParameterError(
                "max_starts_per_hour", f"must be a number of starts per hour in "
                f"[{MIN_STARTS_PER_HOUR:g}, {MAX_STARTS_PER_HOUR:g}] or none, got {value!r}")

    def record(self) -> dict[str, float | None]:
        return {"min_on_minutes": self.min_on_minutes, "min_off_minutes": self.min_off_minutes,
                "max_starts_per_hour": self.max_starts_per_hour}


def _is_number(value: object) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and bool(np.isfinite(value)))


@dataclass(frozen=True)
class ResolvedDefault:
    """The default a run applied to units whose fleet row gives none, and where it came
    from: ``run control``, ``organisation`` or ``none`` (no limit)."""

    value: float
    source: str

    def record(self) -> dict[str, float | str]:
        return {"value": self.value, "source": self.source}


def resolve_default(run_value: float | None, organisation_value: float | None,
                    none_value: float = 0.0) -> ResolvedDefault:
    """The run's own value when it gives one, else the organisation's, else
    ``none_value`` (no limit)."""
    if run_value is not None:
        return ResolvedDefault(float(run_value), "run control")
    if organisation_value is not None:
        return ResolvedDefault(float(organisation_value), "organisation")
    return ResolvedDefault(float(none_value), "none")


@dataclass(frozen=True, eq=False)
class CompressorLimits:
    """Minimum on and off time of every unit [min], (N,) each; 0: no limit. Most starts
    of every unit in any 60 minutes, (N,) [1/h]; inf (or None): no limit."""

    min_on_minutes: FloatArray
    min_off_minutes: FloatArray
    max_starts_per_hour: FloatArray = None  # type: ignore[assignment]  # None: no limit

    def __post_init__(self) -> None:
        if self.max_starts_per_hour is None:
            object.__setattr__(self, "max_starts_per_hour",
                               np.full(np.shape(self.min_on_minutes), np.inf))

    @classmethod
    def resolve(cls, fleet: Fleet, min_on_default_minutes: float = 0.0,
                min_off_default_minutes: float = 0.0,
                max_starts_default_per_hour: float | None = None) -> CompressorLimits:
        """The fleet's per-building limits, the defaults where the fleet gives none
        (nan); no default of starts: no limit."""
        on = np.where(np.isnan(fleet.min_on_minutes), float(min_on_default_minutes),
                      fleet.min_on_minutes)
        off = np.where(np.isnan(fleet.min_off_minutes), float(min_off_default_minutes),
                       fleet.min_off_minutes)
        default = np.inf if max_starts_default_per_hour is None else max_starts_default_per_hour
        starts = np.where(np.isnan(fleet.max_starts_per_hour), float(default),
                          fleet.max_starts_per_hour)
        return cls(on.astype(np.float64), off.astype(np.float64), starts.astype(np.float64))

    @property
    def limits_starts(self) -> bool:
        """True when some unit has a maximum of starts per hour."""
        return bool(np.any(np.isfinite(self.max_starts_per_hour)))

    @property
    def active(self) -> bool:
        """True when some unit has a non-zero minimum or a maximum of starts."""
        return bool(np.any(self.min_on_minutes > 0) or np.any(self.min_off_minutes > 0)
                    or self.limits_starts)

    def starts_allowed(self) -> npt.NDArray[np.int64]:
        """Most starts of each unit in any 60 minutes, as a whole number (N,); a large
        number where there is no limit."""
        cap = np.where(np.isfinite(self.max_starts_per_hour), self.max_starts_per_hour,
                       1e9)
        return np.floor(cap + 1e-9).astype(np.int64)

    def minimum_for(self, hvac_on: npt.ArrayLike) -> FloatArray:
        """Each unit's minimum for the state ``hvac_on`` (N,) [min]."""
        on = np.asarray(hvac_on, dtype=bool)
        return np.where(on, self.min_on_minutes, self.min_off_minutes)


@dataclass(frozen=True, eq=False)
class SpellState:
    """The state every unit is in at the start of a step and for how long.

    hvac_on : (N,) state held during the previous step (or the run's initial state)
    minutes : (N,) time the unit has been in that state [min]; inf: long enough that
        nothing is locked
    start_ages_minutes : (N, C) how long ago each start (OFF to ON) of the last 60
        minutes happened [min]; inf: an empty slot
    """

    hvac_on: BoolArray
    minutes: FloatArray
    start_ages_minutes: FloatArray = None  # type: ignore[assignment]  # None: no starts

    def __post_init__(self) -> None:
        if self.start_ages_minutes is None:
            object.__setattr__(self, "start_ages_minutes",
                               np.full((np.shape(self.hvac_on)[0], 0), np.inf))

    @classmethod
    def initial(cls, fleet: Fleet) -> SpellState:
        """The fleet's ``hvac_on_initial`` (OFF where not given) and
        ``spell_initial_minutes`` (inf where not given: nothing locked); a unit ON for
        less than 60 minutes carries its start."""
        on = np.nan_to_num(fleet.hvac_on_initial, nan=0.0) > 0.5
        minutes = np.where(np.isnan(fleet.spell_initial_minutes), np.inf,
                           fleet.spell_initial_minutes)
        ages = np.where(on & (minutes < START_WINDOW_MINUTES - _EPS_MIN), minutes, np.inf)
        return cls(on, minutes.astype(np.float64), _compact(ages[:, None]))

    def advance(self, hvac_on: npt.ArrayLike, t_step_h: float) -> SpellState:
        """The state after a step held at ``hvac_on``: a unit that kept its state adds the
        step to its spell, one that switched starts a spell one step long; a start (OFF
        to ON) is remembered for 60 minutes."""
        on = np.asarray(hvac_on, dtype=bool)
        kept = on == self.hvac_on
        d = step_minutes(t_step_h)
        started = on & ~self.hvac_on
        ages = np.concatenate([self.start_ages_minutes, np.where(started, 0.0, np.inf)[:, None]],
                              axis=1) + d
        ages[ages >= START_WINDOW_MINUTES - _EPS_MIN] = np.inf
        return SpellState(on.copy(), np.where(kept, self.minutes, 0.0) + d, _compact(ages))

    def recent_starts(self, after_minutes: float = 0.0) -> npt.NDArray[np.int64]:
        """Starts of each unit that will still be inside the 60-minute window
        ``after_minutes`` from now (N,)."""
        ages = self.start_ages_minutes + after_minutes
        return np.asarray((ages < START_WINDOW_MINUTES - _EPS_MIN).sum(axis=1), dtype=np.int64)


def _compact(ages: FloatArray) -> FloatArray:
    """``ages`` without the columns that hold no start."""
    keep = np.isfinite(ages).any(axis=0)
    return np.asarray(ages[:, keep], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class CompressorState:
    """What a controller knows of the compressors at the start of a step."""

    limits: CompressorLimits
    spell: SpellState
    t_step_h: float

    @property
    def start_blocked(self) -> BoolArray:
        """Units OFF whose starts of the last 60 minutes already reach their maximum: they
        may not start this step (N,)."""
        if not self.limits.limits_starts:
            return np.zeros(self.spell.hvac_on.shape[0], dtype=bool)
        full = self.spell.recent_starts() + 1 > self.limits.starts_allowed()
        return np.asarray(~self.spell.hvac_on & full, dtype=bool)

    @property
    def locked(self) -> BoolArray:
        """Units that must keep their state this step (N,): a spell shorter than its
        minimum, or an OFF unit that may not start again yet."""
        need = self.limits.minimum_for(self.spell.hvac_on)
        return np.asarray((self.spell.minutes < need - _EPS_MIN) | self.start_blocked,
                          dtype=bool)

    @property
    def locked_on(self) -> BoolArray:
        """Units locked ON (N,)."""
        return self.locked & self.spell.hvac_on

    @property
    def locked_off(self) -> BoolArray:
        """Units locked OFF (N,)."""
        return self.locked & ~self.spell.hvac_on

    def allowed_sequences(self, seqs: np.ndarray) -> BoolArray:
        """(N, S): which of the (S, H) on/off sequences keep every unit's minimums.

        A sequence is allowed when every spell that ends within the horizon, the carried-in
        one included, lasted at least its minimum; the spell still running at the end of
        the horizon is not judged (it may continue beyond).
        """
        on_seq = np.asarray(seqs, dtype=np.float64) > 0.5  # (S, H)
        d = step_minutes(self.t_step_h)
        n, n_seq = self.spell.hvac_on.shape[0], on_seq.shape[0]
        state = np.broadcast_to(self.spell.hvac_on[:, None], (n, n_seq)).copy()
        length = np.broadcast_to(self.spell.minutes[:, None], (n, n_seq)).copy()
        min_on = self.limits.min_on_minutes[:, None]
        min_off = self.limits.min_off_minutes[:, None]
        ok = np.ones((n, n_seq), dtype=bool)
        starts_limited = self.limits.limits_starts
        allowed = self.limits.starts_allowed()[:, None]
        window: list[tuple[int, BoolArray]] = []  # (step, starts (N, S)) of the last hour
        for t in range(on_seq.shape[1]):
            switch = on_seq[None, :, t] != state
            need = np.where(state, min_on, min_off)
            ok &= ~switch | (length >= need - _EPS_MIN)
            if starts_limited:
                # a start at t: with the run's starts and the sequence's own of the last
                # 60 minutes it must stay within the unit's maximum
                started = switch & on_seq[None, :, t]
                window = [(s, a) for s, a in window
                          if (t - s) * d < START_WINDOW_MINUTES - _EPS_MIN]
                window.append((t, started))
                count = self.spell.recent_starts(t * d)[:, None] + sum(a for _, a in window)
                ok &= ~started | (count <= allowed)
            state = np.where(switch, on_seq[None, :, t], state)
            length = np.where(switch, 0.0, length) + d
        return ok


def starts_in_hour(hvac_on: npt.ArrayLike, t_step_h: float,
                   initial_on: npt.ArrayLike | None = None) -> npt.NDArray[np.int64]:
    """(K, N): at each step where a unit starts (OFF to ON; the first step against
    ``initial_on``, OFF where not given), the starts in the 60 minutes up to and including
    it; 0 where it does not start."""
    u = np.asarray(hvac_on) > 0
    k, n = u.shape
    prev = np.zeros(n, dtype=bool) if initial_on is None else np.asarray(initial_on) > 0.5
    started = u & ~np.vstack([prev[None, :], u[:-1]]) if k else u
    span = max(1, int(np.ceil(START_WINDOW_MINUTES / step_minutes(t_step_h) - _EPS_MIN)))
    cum = np.vstack([np.zeros((1, n), dtype=np.int64), np.cumsum(started, axis=0)])
    lo = np.maximum(np.arange(k) - span + 1, 0)
    window = cum[np.arange(k) + 1] - cum[lo]
    return np.where(started, window, 0).astype(np.int64)


def start_summary(hvac_on: npt.ArrayLike, limits: CompressorLimits, t_step_h: float,
                  initial_on: npt.ArrayLike | None = None) -> dict[str, float | int]:
    """The most starts of any unit in any 60 minutes, and the starts that exceeded the
    unit's maximum (0 for every run: a hard limit)."""
    counts = starts_in_hour(hvac_on, t_step_h, initial_on)
    over = counts > limits.starts_allowed()[None, :]
    return {"max_starts_in_any_hour": int(counts.max(initial=0)),
            "starts_over_limit": int(over.sum())}


def spell_lengths_steps(hvac_on: npt.ArrayLike) -> list[tuple[int, int, bool, bool, bool]]:
    """Every spell of every unit of a (K, N) on/off record.

    Returns (unit, length [steps], ON?, first of the run?, last of the run?) per spell.
    """
    u = np.asarray(hvac_on) > 0
    out: list[tuple[int, int, bool, bool, bool]] = []
    k = u.shape[0]
    for j in range(u.shape[1]):
        col = u[:, j]
        edges = np.flatnonzero(col[1:] != col[:-1]) + 1
        starts = np.concatenate([[0], edges])
        ends = np.concatenate([edges, [k]])
        for i, (a, b) in enumerate(zip(starts, ends, strict=True)):
            out.append((j, int(b - a), bool(col[a]), i == 0, i == len(starts) - 1))
    return out


@dataclass(frozen=True)
class SpellSummary:
    """Starts and spells of a run (all spells judged are complete: the first spell of the
    run, which started before it, and the last, which the run's end cut, are left out).

    starts_per_unit_per_day_mean, _max : OFF→ON switches inside the run per unit per day
    spell_shortest_on_minutes, ... : over every unit's complete spells [min] (nan: none)
    spells_shorter_than_minimum : complete spells shorter than their unit's minimum
    """

    starts_per_unit_per_day_mean: float
    starts_per_unit_per_day_max: float
    spell_shortest_on_minutes: float
    spell_longest_on_minutes: float
    spell_shortest_off_minutes: float
    spell_longest_off_minutes: float
    spells_shorter_than_minimum: int


def spell_summary(hvac_on: npt.ArrayLike, t_step_h: float,
                  limits: CompressorLimits | None) -> SpellSummary:
    """:class:`SpellSummary` of a (K, N) on/off record at steps of ``t_step_h`` [h]."""
    u = np.asarray(hvac_on).astype(np.int16)
    k = u.shape[0]
    days = k * t_step_h / 24.0
    starts = (np.diff(u, axis=0) > 0).sum(axis=0) if k > 1 else np.zeros(u.shape[1])
    per_day = starts / days if days > 0 else np.zeros(u.shape[1])
    d = step_minutes(t_step_h)
    lengths: dict[bool, list[float]] = {True: [], False: []}
    short = 0
    for j, steps, on, first, last in spell_lengths_steps(u):
        if first or last:
            continue
        lengths[on].append(steps * d)
        if limits is not None:
            need = limits.min_on_minutes[j] if on else limits.min_off_minutes[j]
            short += int(steps * d < need - _EPS_MIN)

    def ext(values: list[float], fn: str) -> float:
        return float(getattr(np, fn)(values)) if values else float("nan")

    return SpellSummary(
        starts_per_unit_per_day_mean=float(np.mean(per_day)) if per_day.size else 0.0,
        starts_per_unit_per_day_max=float(np.max(per_day)) if per_day.size else 0.0,
        spell_shortest_on_minutes=ext(lengths[True], "min"),
        spell_longest_on_minutes=ext(lengths[True], "max"),
        spell_shortest_off_minutes=ext(lengths[False], "min"),
        spell_longest_off_minutes=ext(lengths[False], "max"),
        spells_shorter_than_minimum=short,
    )
