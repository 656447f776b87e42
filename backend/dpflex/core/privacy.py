"""Differential-privacy noise on the aggregate PV and its accounting (docs/privacy.md).

The coordinator releases the reference ``P_NetPV = P_PV - P_DPPV``. The release is made
*inside* a vetted mechanism: the PV vector goes into OpenDP's ``make_laplace`` (default)
or ``make_gaussian`` and the mechanism's output *is* the reference. Both noise laws are
symmetric about 0, so ``P_PV + Z`` has the law of ``P_PV - Z``; the noise is recovered
afterwards as ``noise_kw = pv_kw - reference_kw`` (docs/formats.md). Nothing computed
from the data in floating point happens before the release (Mironov 2012).

Neighbouring inputs are PV vectors that differ by at most ``sensitivity_kw`` in one step
(event-level DP), i.e. an L1 (Laplace) or L2 (Gaussian) distance of ``sensitivity_kw``.

A seeded mode (``PrivacySpec(seed=...)``) draws the noise with numpy's
``default_rng(seed)`` instead. It is reproducible, for research and tests, and it is
**not** private (floating-point sampling, predictable seed); it is labelled as such in
every release (``seeded=True`` and ``library``).

Accounting (:func:`privacy_accounting`) reports every figure docs/privacy.md asks for: per step,
per hour, per day, the whole run under basic composition, and a tighter whole-run
(epsilon, delta) from OpenDP's zCDP accountant.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass
from functools import lru_cache
from importlib import metadata
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from dpflex.core import opendp_api as dp
from dpflex.core.accounting import MECHANISMS as MECHANISMS  # defined once, there
from dpflex.core.errors import PrivacyParameterError

FloatArray = npt.NDArray[np.float64]

DEFAULT_DELTA_RUN = 1e-6
"""Default delta at which the whole-run (epsilon, delta) figure is reported."""

MAX_OPENDP_COMPOSITION = 4096
"""Up to this many steps the run is composed by OpenDP itself (``make_composition`` over
one measurement per step; its privacy map costs O(n)). Beyond it the zCDP budgets are
added analytically (zCDP composes additively, Bun & Steinke 2016, Lemma 2.3) and the sum
is handed to OpenDP's zCDP -> (epsilon, delta) conversion through a Gaussian measurement
of exactly that rho."""

_WINDOW_TOLERANCE = 1e-9
"""Relative slack when counting steps per window, so that 1 / (1/6) counts as 6 steps."""


def _opendp_version() -> str:
    try:
        return metadata.version("opendp")
    except metadata.PackageNotFoundError:  # pragma: no cover - opendp is a hard dependency
        return "unknown"


def _enable_opendp() -> None:
    # make_laplace, make_gaussian and the combinators are "contrib" in OpenDP 0.16.
    dp.enable_features("contrib")


EPSILON_RANGE = (1e-6, 1e3)
"""Accepted per-step epsilon [-]: below 1e-6 the noise drowns any fleet, above 1e3 the
guarantee is void and OpenDP's accounting overflows."""

SENSITIVITY_KW_RANGE = (1e-6, 1e6)
"""Accepted sensitivity Delta Q [kW] (1 mW to 1 GW)."""

DELTA_RANGE = (1e-20, 1.0)
"""Accepted per-step delta [-]: at least 1e-20, strictly below 1."""

MAX_SCALE_KW = 1e9
"""Largest noise scale (Laplace b or Gaussian sigma) a release may use [kW]; larger ones
would give noise samples, sums and squares that overflow."""


def _as_number(parameter: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise PrivacyParameterError(parameter, f"must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise PrivacyParameterError(parameter, f"must be a finite number, got {number!r}")
    return number


def _as_positive_finite(parameter: str, value: object) -> float:
    number = _as_number(parameter, value)
    if number <= 0.0:
        raise PrivacyParameterError(parameter, f"must be a finite number > 0, got {number!r}")
    return number


def _in_range(parameter: str, value: object, bounds: tuple[float, float]) -> float:
    number = _as_number(parameter, value)
    low, high = bounds
    if not low <= number <= high:
        raise PrivacyParameterError(
            parameter, f"must lie in [{low:g}, {high:g}], got {number!r}")
    return number


def _as_probability(parameter: str, value: object) -> float:
    number = _as_number(parameter, value)
    low, high = DELTA_RANGE
    if not (low <= number < high):
        raise PrivacyParameterError(
            parameter, f"must lie in [{low:g}, {high:g}) (strictly below 1), got {number!r}")
    return number


def _search_gaussian_sigma_kw(epsilon: float, delta: float, sensitivity_kw: float) -> float:
    """Smallest sigma [kW] OpenDP certifies as (epsilon, delta)-DP for one release.

    The chain is ``make_gaussian`` (rho = Delta^2 / (2 sigma^2) zCDP) ->
    ``make_zCDP_to_approxDP`` -> ``make_fix_delta(delta)``; ``dp.binary_search`` over
    sigma with the chain's ``check(sensitivity_kw, (epsilon, delta))`` as predicate
    returns the nearest *passing* sigma, so the certified epsilon never exceeds the
    requested one. A sigma whose budget overflows OpenDP's conversion counts as failing.
    """
    _enable_opendp()
    space = dp.atom_domain(T=float, nan=False), dp.absolute_distance(T=float)

    def certified(sigma: float) -> bool:
        try:
            gaussian = dp.m.make_gaussian(*space, scale=sigma)
            chain = dp.c.make_fix_delta(dp.c.make_zCDP_to_approxDP(gaussian), delta)
            return bool(chain.check(sensitivity_kw, (epsilon, delta)))
        except dp.OpenDPException:
            return False

    try:
        sigma = dp.binary_search(certified, bounds=(None, None), T=float)
    except Exception as err:  # OpenDPException, ValueError from the search
        raise PrivacyParameterError(
            "epsilon",
            f"no Gaussian scale gives ({epsilon}, {delta})-DP at sensitivity "
            f"{sensitivity_kw} kW: {err}",
        ) from err
    return float(sigma)


# The cached names wrap plain functions (here and below) so that mutation testing, which
# leaves decorated functions alone, reaches the code that computes the scale (make mutation).
_gaussian_sigma_kw = lru_cache(maxsize=256)(_search_gaussian_sigma_kw)


@dataclass(frozen=True)
class DailyTarget:
    """A daily privacy target and what the calibration counted (``docs/privacy.md``).

    Attributes
    ----------
    epsilon_per_day : target epsilon per any 24-hour window [-]
    delta : target delta [-]
    steps_per_day_private : private steps the calibration composed per 24 hours
    achieved_epsilon_per_day : PLD epsilon of those steps at ``delta`` [-]
    basic_epsilon_per_day : basic-composition figure of the same day [-]
    """

    epsilon_per_day: float
    delta: float
    steps_per_day_private: int
    achieved_epsilon_per_day: float
    basic_epsilon_per_day: float

    def as_dict(self) -> dict[str, float | int]:
        return dict(asdict(self))


@dataclass(frozen=True, kw_only=True)
class PrivacySpec:
    """What noise protects the released reference, per control step (keyword-only).

    Attributes
    ----------
    mechanism : ``"laplace"`` (default, pure epsilon-DP per step) or ``"gaussian"``
        ((epsilon, delta)-DP per step, analysed in zCDP)
    epsilon : per-step privacy budget [-], in EPSILON_RANGE [1e-6, 1e3]
    sensitivity_kw : Delta Q, the most one household can change the aggregate PV in one
        step [kW], in SENSITIVITY_KW_RANGE [1e-6, 1e6]; public knowledge
    delta : per-step delta [-] in DELTA_RANGE [1e-20, 1); required for ``"gaussian"``;
        for ``"laplace"`` it is range-checked when given but ignored (pure DP has
        delta = 0)

    The resulting noise scale (:attr:`scale_kw`) must be at most MAX_SCALE_KW.
    seed : None (default) -> OpenDP's vetted, unseeded sampler; a non-negative int ->
        reproducible numpy ``default_rng(seed)`` sampling, labelled, **not private**
    noise_scale_kw : None (default: the scale follows from ``epsilon``), or the noise
        scale [kW] chosen by calibration to a daily target (:func:`calibrated_spec`);
        Laplace: ``epsilon`` must then be ``sensitivity_kw / noise_scale_kw``
    daily_target : the daily (epsilon, delta) target the scale was calibrated to, or None

    Raises
    ------
    PrivacyParameterError
        naming ``mechanism``, ``epsilon``, ``sensitivity_kw``, ``delta``, ``seed`` or
        ``noise_scale_kw``.
    """

    mechanism: str = "laplace"
    epsilon: float
    sensitivity_kw: float
    delta: float | None = None
    seed: int | None = None
    noise_scale_kw: float | None = None
    daily_target: DailyTarget | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mechanism, str) or self.mechanism not in MECHANISMS:
            raise PrivacyParameterError(
                "mechanism", f"must be one of {', '.join(MECHANISMS)}, got {self.mechanism!r}"
            )
        object.__setattr__(self, "epsilon", _in_range("epsilon", self.epsilon, EPSILON_RANGE))
        object.__setattr__(self, "sensitivity_kw", _in_range(
            "sensitivity_kw", self.sensitivity_kw, SENSITIVITY_KW_RANGE))
        if self.delta is not None:
            object.__setattr__(self, "delta", _as_probability("delta", self.delta))
        elif self.mechanism == "gaussian":
            raise PrivacyParameterError(
                "delta", "the gaussian mechanism needs a delta strictly between 0 and 1"
            )
        if self.seed is not None:
            if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
                raise PrivacyParameterError(
                    "seed", f"must be None or a non-negative integer, got {self.seed!r}"
                )
            if int(self.seed) < 0:
                raise PrivacyParameterError(
                    "seed", f"must be a non-negative integer, got {self.seed!r}"
                )
            object.__setattr__(self, "seed", int(self.seed))
        if self.noise_scale_kw is not None:
            scale = _as_positive_finite("noise_scale_kw", self.noise_scale_kw)
            object.__setattr__(self, "noise_scale_kw", scale)
            if self.mechanism == "laplace" and not math.isclose(
                    self.epsilon * scale, self.sensitivity_kw, rel_tol=1e-12):
                raise PrivacyParameterError(
                    "noise_scale_kw", f"{scale:g} kW does not match epsilon "
                    f"{self.epsilon:g} at sensitivity {self.sensitivity_kw:g} kW "
                    "(Laplace: b = sensitivity / epsilon)")
        scale_kw = self.scale_kw  # an impossible (epsilon, delta) surfaces now, not later
        if not (math.isfinite(scale_kw) and 0.0 < scale_kw <= MAX_SCALE_KW):
            raise PrivacyParameterError(
                "epsilon", f"with sensitivity_kw = {self.sensitivity_kw:g} kW the noise scale "
                f"would be {scale_kw:g} kW; at most {MAX_SCALE_KW:g} kW is accepted "
                "(raise epsilon or lower sensitivity_kw)")

    @property
    def scale_kw(self) -> float:
        """Noise scale [kW].

        Laplace: b = sensitivity_kw / epsilon. Gaussian: the standard deviation sigma
        that makes ONE release (epsilon, delta)-DP, found by OpenDP: the smallest sigma
        whose zCDP budget rho = Delta^2 / (2 sigma^2), passed through OpenDP's zCDP ->
        (epsilon, delta) conversion (Canonne, Kamath & Steinke 2020), yields at most
        ``epsilon`` at ``delta``. (This is the zCDP route docs/privacy.md asks for, not the
        analytic Gaussian mechanism of Balle & Wang 2018, which would give a slightly
        smaller sigma.) A calibrated spec returns its ``noise_scale_kw``.
        """
        if self.noise_scale_kw is not None:
            return self.noise_scale_kw
        return _noise_scale_kw(self.mechanism, self.epsilon, self.sensitivity_kw, self.delta)

    @property
    def seeded(self) -> bool:
        """True in the reproducible numpy mode, which is NOT private."""
        return self.seed is not None

    @property
    def library(self) -> str:
        """Which sampler :func:`release_reference_kw` will use, e.g.
        ``"opendp 0.16.0 make_laplace"`` (a preview: a release records the sampler that
        actually drew it, in :attr:`NoiseRelease.library`)."""
        if self.seed is None:
            return _opendp_label(self.mechanism)
        return _numpy_label(self.mechanism, self.seed)


def _noise_scale_kw(
    mechanism: str, epsilon: float, sensitivity_kw: float, delta: float | None
) -> float:
    """:attr:`PrivacySpec.scale_kw` [kW]."""
    if mechanism == "laplace":
        return sensitivity_kw / epsilon
    assert delta is not None  # enforced by PrivacySpec.__post_init__
    return _gaussian_sigma_kw(epsilon, delta, sensitivity_kw)


def _opendp_label(mechanism: str) -> str:
    return f"opendp {_opendp_version()} make_{mechanism}"


def _numpy_label(mechanism: str, seed: int) -> str:
    draw = "laplace" if mechanism == "laplace" else "normal"
    return f"numpy {np.__version__} default_rng({seed}).{draw} (reproducible, not private)"


@dataclass(frozen=True, eq=False)
class NoiseRelease:
    """One release of the reference, with the noise it carries.

    Attributes
    ----------
    reference_kw : released reference P_NetPV [kW], the mechanism's output (unclipped)
    noise_kw : pv_kw - reference_kw [kW], so that reference_kw = pv_kw - noise_kw;
        internal, not covered by the guarantee on its own (it reveals pv_kw together
        with the reference)
    seeded : True when drawn in the reproducible numpy mode (NOT private); set by the
        code path that drew the noise
    library : the sampler that drew the noise, set by that code path (same wording as
        :attr:`PrivacySpec.library`), e.g. ``"opendp 0.16.0 make_laplace"``
    """

    reference_kw: FloatArray
    noise_kw: FloatArray
    seeded: bool
    library: str


def opendp_measurement(spec: PrivacySpec) -> Any:
    """The OpenDP measurement that releases a PV vector under ``spec``.

    Input: a vector of finite float64 [kW]; Laplace uses the L1 distance, Gaussian the L2
    distance (one step changed by ``sensitivity_kw``). Its privacy map at
    ``spec.sensitivity_kw`` is ``epsilon`` (Laplace, pure DP) or rho (Gaussian, zCDP).

    Parameters
    ----------
    spec : the privacy specification (its ``seed`` is ignored here)

    Returns
    -------
    opendp.mod.Measurement
    """
    _enable_opendp()
    return _cached_measurement(spec.mechanism, spec.scale_kw)


def _make_measurement(mechanism: str, scale_kw: float) -> Any:
    domain = dp.vector_domain(dp.atom_domain(T=float, nan=False))
    if mechanism == "laplace":
        return dp.m.make_laplace(domain, dp.l1_distance(T=float), scale=scale_kw)
    return dp.m.make_gaussian(domain, dp.l2_distance(T=float), scale=scale_kw)


_cached_measurement = lru_cache(maxsize=64)(_make_measurement)


def _check_pv(pv_kw: npt.ArrayLike) -> FloatArray:
    try:
        pv = np.array(pv_kw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise PrivacyParameterError("pv_kw", f"must be a vector of numbers [kW]: {err}") from err
    if pv.ndim != 1:
        raise PrivacyParameterError(
            "pv_kw", f"must be a 1-D vector (one value per step), got shape {pv.shape}"
        )
    if not np.all(np.isfinite(pv)):
        bad = int(np.flatnonzero(~np.isfinite(pv))[0])
        raise PrivacyParameterError("pv_kw", f"must be finite, step {bad} is {float(pv[bad])}")
    return pv


def release_reference_kw(
    spec: PrivacySpec, pv_kw: npt.ArrayLike, public: npt.ArrayLike | None = None
) -> NoiseRelease:
    """Release the reference P_NetPV = P_PV - P_DPPV through the mechanism of ``spec``.

    The PV vector goes into the mechanism and the mechanism's output is the reference;
    the noise is then ``pv_kw - reference_kw``. Each step gets independent noise. Call
    this once per run on the whole PV vector: in seeded mode the same seed gives the same
    noise on every call.

    Public steps (``public`` True: the sun more than 6 degrees below the horizon, see
    :mod:`dpflex.core.public_instants`) have PV 0 by definition of the data domain: they
    are released as exactly 0 without noise and spend nothing. Their ``noise_kw`` is
    ``pv_kw`` there, so that ``reference_kw = pv_kw - noise_kw`` still holds. Only the
    private steps go through the mechanism (in seeded mode they take the draws in order).

    Parameters
    ----------
    spec : privacy specification
    pv_kw : aggregate PV, one value per step [kW], 1-D, finite
    public : None (every step private) or one bool per step, True where public

    Returns
    -------
    NoiseRelease
        read-only ``reference_kw`` and ``noise_kw`` [kW], of the length of ``pv_kw``

    Raises
    ------
    PrivacyParameterError
        ``pv_kw`` is not a finite 1-D vector, or ``public`` not one bool per step.
    """
    pv = _check_pv(pv_kw)
    mask = _check_public(public, pv.size)
    private_pv = pv if mask is None else pv[~mask]
    # each path returns the sampler that drew the reference: the label is the path's own
    if spec.seed is None:
        drawn, seeded, library = _release_with_opendp(spec, private_pv)
    else:
        drawn, seeded, library = _release_with_numpy(spec, spec.seed, private_pv)
    if mask is None:
        reference = drawn
    else:
        reference = np.zeros(pv.size, dtype=np.float64)
        reference[~mask] = drawn
    noise = pv - reference
    reference.setflags(write=False)
    noise.setflags(write=False)
    return NoiseRelease(reference_kw=reference, noise_kw=noise, seeded=seeded, library=library)


def _check_public(public: npt.ArrayLike | None, n: int) -> npt.NDArray[np.bool_] | None:
    if public is None:
        return None
    mask = np.asarray(public)
    if mask.shape != (n,) or mask.dtype != np.bool_:
        raise PrivacyParameterError(
            "public", f"must be one bool per step ({n}), got {mask.dtype} of shape "
            f"{mask.shape}")
    return mask


def _release_with_opendp(spec: PrivacySpec, pv: FloatArray) -> tuple[FloatArray, bool, str]:
    """The reference drawn by OpenDP's measurement, ``seeded=False`` and its sampler."""
    library = _opendp_label(spec.mechanism)
    if pv.size == 0:
        return np.empty(0, dtype=np.float64), False, library
    released = opendp_measurement(spec)(pv.tolist())
    reference = np.asarray(released, dtype=np.float64)
    if reference.shape != pv.shape:  # pragma: no cover - OpenDP contract
        raise RuntimeError(f"OpenDP returned shape {reference.shape}, expected {pv.shape}")
    return reference, False, library


def _release_with_numpy(
    spec: PrivacySpec, seed: int, pv: FloatArray
) -> tuple[FloatArray, bool, str]:
    """The reference drawn by numpy's seeded generator (NOT private), ``seeded=True`` and
    its sampler."""
    rng = np.random.default_rng(seed)
    if spec.mechanism == "laplace":
        draws = rng.laplace(0.0, spec.scale_kw, size=pv.size)
    else:
        draws = rng.normal(0.0, spec.scale_kw, size=pv.size)
    return pv + draws, True, _numpy_label(spec.mechanism, seed)


def sample_noise_kw(spec: PrivacySpec, n: int) -> FloatArray:
    """``n`` noise draws [kW] from the sampler of ``spec`` (the release of a zero vector).

    Parameters
    ----------
    spec : privacy specification
    n : number of draws, >= 0

    Returns
    -------
    numpy.ndarray
        read-only float64 vector of length ``n`` [kW]
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or int(n) < 0:
        raise PrivacyParameterError("n", f"must be a non-negative integer, got {n!r}")
    return release_reference_kw(spec, np.zeros(int(n), dtype=np.float64)).noise_kw


@dataclass(frozen=True)
class PrivacyAccounting:
    """Every privacy figure of one run (docs/privacy.md: all of them, not the flattering one).

    Attributes
    ----------
    epsilon_per_step : event-level epsilon of one step [-] (Laplace: pure; Gaussian: at
        ``delta_per_step``)
    epsilon_per_hour : epsilon of any one-hour window [-] (Laplace: basic composition,
        pure; Gaussian: zCDP composition converted at ``delta_run_approx``)
    epsilon_per_day : the same for any 24-hour window [-]
    epsilon_run_pure : whole run under basic composition, n_steps * epsilon [-]; None for
        the Gaussian mechanism, which has no pure-DP guarantee
    epsilon_run_approx : whole run epsilon at ``delta_run_approx`` from OpenDP's zCDP
        accountant [-]; for Laplace never above ``epsilon_run_pure``
    delta_run_approx : delta of the whole-run (and, for Gaussian, hour/day) figures [-]
    delta_per_step : per-step delta [-] (Gaussian), None for Laplace (pure DP)
    steps : number of steps of the run
    steps_per_hour : most steps of the run inside any one-hour window
    steps_per_day : most steps of the run inside any 24-hour window
    method : the accountant and conversions used, in plain words
    rho_per_step : zCDP budget of one step [-] (Laplace: epsilon^2 / 2)
    rho_run : zCDP budget of the whole run [-]
    protection : what the per-step epsilon protects, :func:`protection_of`: ``"private"``,
        ``"weak"`` (above :data:`WEAK_ABOVE_EPSILON`) or ``"none"`` (above
        :data:`NONE_ABOVE_EPSILON`)
    protection_note : the same in plain words, with the likelihood ratio e^epsilon
    guarantee : the tight PLD figure and the basic-composition upper bound per step, per
        24 hours, per 30 days and per 365 days at ``delta_run_approx``
        (:func:`dpflex.core.accounting.guarantee_figures`), for the noise kept up day
        after day at ``steps_per_day_private`` private steps per day
    epsilon_per_day_pld : the PLD figure of a 24-hour window [-] (``guarantee``)
    steps_per_day_private : private steps composed per 24 hours by ``guarantee``
    public_steps : steps released as 0 without noise (public instants), 0 without a
        location
    daily_target : the daily (epsilon, delta) target the noise was calibrated to, or None
    """

    epsilon_per_step: float
    epsilon_per_hour: float
    epsilon_per_day: float
    epsilon_run_pure: float | None
    epsilon_run_approx: float
    delta_run_approx: float
    delta_per_step: float | None
    steps: int
    steps_per_hour: int
    steps_per_day: int
    method: str
    rho_per_step: float
    rho_run: float
    protection: str = ""
    protection_note: str = ""
    guarantee: dict[str, Any] | None = None
    epsilon_per_day_pld: float | None = None
    steps_per_day_private: int | None = None
    public_steps: int = 0
    daily_target: dict[str, Any] | None = None

    def as_dict(self) -> dict[str, Any]:
        """Plain, JSON-ready dictionary (no inf or nan: missing figures are None)."""
        return dict(asdict(self))


WEAK_ABOVE_EPSILON = 1.0
"""Above this per-step epsilon the protection is called weak: e^epsilon > e ≈ 2.7."""
NONE_ABOVE_EPSILON = 10.0
"""Above this per-step epsilon there is no meaningful protection: e^epsilon > 22,000."""


def protection_of(epsilon_per_step: float) -> tuple[str, str]:
    """(level, words) of a per-step epsilon: level ``"private"``, ``"weak"`` or ``"none"``;
    the words state the likelihood ratio e^epsilon, the most by which one step's release
    can change an observer's odds about one household's contribution to it."""
    eps = float(epsilon_per_step)
    ratio = f"{math.exp(eps):.3g}" if eps < 700 else f"10^{eps / math.log(10):.0f}"
    odds = (f"one step's release can change an observer's odds about one household's "
            f"contribution to it by up to e^ε = {ratio} times")
    if eps > NONE_ABOVE_EPSILON:
        return "none", (f"No meaningful protection: ε = {eps:g} per step is above "
                        f"{NONE_ABOVE_EPSILON:g}; {odds}.")
    if eps > WEAK_ABOVE_EPSILON:
        return "weak", (f"Weak protection: ε = {eps:g} per step is above "
                        f"{WEAK_ABOVE_EPSILON:g}; {odds}.")
    return "private", f"ε = {eps:g} per step: {odds}."


def _protection_fields(epsilon_per_step: float) -> dict[str, str]:
    level, words = protection_of(epsilon_per_step)
    return {"protection": level, "protection_note": words}


def _steps_in_window(window_h: float, t_step_h: float, n_steps: int) -> int:
    """Most step starts a half-open window of ``window_h`` hours can hold, capped by the run.

    Equals round(window / step) when the step divides the window (10 min, 15 min, 1 h),
    ceil(window / step) otherwise, and at least 1.
    """
    ratio = window_h / t_step_h
    if not math.isfinite(ratio) or ratio >= n_steps:  # a step of 5e-324 h overflows
        return n_steps
    steps = max(1, math.ceil(ratio * (1.0 - _WINDOW_TOLERANCE)))
    return min(steps, n_steps)


def _composed_zcdp(step_zcdp: Any, n: int) -> tuple[Any, bool]:
    """n-fold composition of a zCDP measurement, and whether OpenDP composed it itself."""
    if n == 1:
        return step_zcdp, True
    if n <= MAX_OPENDP_COMPOSITION:
        return dp.c.make_composition([step_zcdp] * n), True
    return None, False


def _approx_epsilon(zcdp_measurement: Any, d_in: float, delta: float) -> float:
    """Epsilon at ``delta`` of a zCDP measurement, by OpenDP make_zCDP_to_approxDP.

    inf when OpenDP's conversion overflows (rho far beyond any meaningful budget).
    """
    profile = cast(Any, dp.c.make_zCDP_to_approxDP(zcdp_measurement)).map(d_in)
    try:
        return float(profile.epsilon(delta))
    except dp.OpenDPException:
        return math.inf


def _zcdp_epsilon(rho: float, delta: float, sensitivity_kw: float) -> float:
    """OpenDP's zCDP -> (epsilon, delta) conversion of a budget ``rho``.

    The budget is carried by a Gaussian measurement whose privacy map at
    ``sensitivity_kw`` is at least ``rho`` (sigma shrunk by 1e-12 against rounding).
    """
    space = dp.atom_domain(T=float, nan=False), dp.absolute_distance(T=float)
    sigma = sensitivity_kw / math.sqrt(2.0 * rho) * (1.0 - 1e-12)
    carrier = dp.m.make_gaussian(*space, scale=sigma)
    if float(cast(Any, carrier).map(sensitivity_kw)) < rho:  # pragma: no cover - defensive
        raise RuntimeError("rho carrier under-states the budget")
    return _approx_epsilon(carrier, sensitivity_kw, delta)


def zcdp_to_epsilon(rho: float, delta: float) -> float:
    """Epsilon at ``delta`` of a ``rho``-zCDP budget, by the conversion the run accounting
    uses (OpenDP ``make_zCDP_to_approxDP``, Canonne, Kamath & Steinke 2020).

    Parameters
    ----------
    rho : zCDP budget [-], finite, > 0
    delta : [-], in (0, 1)

    Returns
    -------
    float
        epsilon [-]; inf when OpenDP's conversion overflows

    Raises
    ------
    PrivacyParameterError
        naming ``rho`` or ``delta``.
    """
    budget = _as_positive_finite("rho", rho)
    at = _as_probability("delta", delta)
    _enable_opendp()
    return _zcdp_epsilon(budget, at, 1.0)


def _run_zcdp(
    step_zcdp: Any, n: int, rho_step: float, delta: float, d_in: float
) -> tuple[float, float, str]:
    """(rho_total, epsilon at delta, how) for n steps of ``step_zcdp``."""
    composed, by_opendp = _composed_zcdp(step_zcdp, n)
    if by_opendp:
        rho_total = float(composed.map(d_in))
        eps = _approx_epsilon(composed, d_in, delta)
        how = (
            f"the {n} steps composed by OpenDP make_composition (rho adds up)"
            if n > 1
            else "a single step"
        )
        return rho_total, eps, how
    rho_total = n * rho_step
    eps = _zcdp_epsilon(rho_total, delta, d_in)
    how = (
        f"the {n} steps composed analytically as {n} x rho (zCDP adds up; above "
        f"{MAX_OPENDP_COMPOSITION} steps OpenDP's O(n) composition is skipped)"
    )
    return rho_total, eps, how


def privacy_accounting(
    spec: PrivacySpec, n_steps: int, t_step_h: float, delta_run: float | None = None,
    *, public: npt.ArrayLike | None = None, steps_per_day_private: int | None = None,
) -> PrivacyAccounting:
    """Privacy figures of a run of ``n_steps`` releases under ``spec``.

    With ``public`` (one bool per step, True where the step is public: released as 0, no
    noise, nothing spent) only the private steps count: per hour and per day the most
    private steps of any window, the whole run its private steps. ``guarantee`` adds the
    tight PLD figure and the basic upper bound per step, 24 hours, 30 and 365 days
    (dp-accounting, :mod:`dpflex.core.accounting`) at ``steps_per_day_private`` private
    steps per day: given, else the calibration's count, else the steps of a full 24-hour
    window (without public steps) or the run's most private steps in one (with them).
    ``delta_run`` None: the daily target's delta, else :data:`DEFAULT_DELTA_RUN`.

    Laplace (pure epsilon-DP per step): per hour / per day / whole run by basic
    composition (w * epsilon for a window of w steps); the tighter whole-run figure
    converts each step to rho = epsilon^2 / 2 zCDP (OpenDP ``make_pureDP_to_zCDP``,
    Bun & Steinke 2016), composes the n steps (rho adds up) and converts to
    (epsilon, delta_run) with OpenDP ``make_zCDP_to_approxDP`` (Canonne, Kamath &
    Steinke 2020); the result is capped at n * epsilon, since pure n*epsilon-DP is
    also (n*epsilon, delta)-DP.

    Gaussian ((epsilon, delta)-DP per step): per step as specified; each step is
    rho = Delta^2 / (2 sigma^2) zCDP, and hours, days and the run compose in zCDP and
    are converted at ``delta_run``. ``epsilon_run_pure`` is None.

    Parameters
    ----------
    spec : privacy specification
    n_steps : number of steps (releases) of the run, >= 1
    t_step_h : step length [h], > 0
    delta_run : delta of the whole-run (epsilon, delta) figure [-], in (0, 1)

    Returns
    -------
    PrivacyAccounting

    Raises
    ------
    PrivacyParameterError
        naming ``n_steps``, ``t_step_h``, ``delta_run``, ``public`` or
        ``steps_per_day_private``.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) or n_steps < 1:
        raise PrivacyParameterError("n_steps", f"must be an integer >= 1, got {n_steps!r}")
    n_all = int(n_steps)
    step_h = _as_positive_finite("t_step_h", t_step_h)
    if delta_run is None:
        delta_run = (DEFAULT_DELTA_RUN if spec.daily_target is None
                     else spec.daily_target.delta)
    delta = _as_probability("delta_run", delta_run)
    mask = _check_public(public, n_all)
    hour_window = _steps_in_window(1.0, step_h, n_all)
    day_window = _steps_in_window(24.0, step_h, n_all)
    if mask is None:
        n, per_hour, per_day = n_all, hour_window, day_window
    else:
        private = (~mask).astype(np.int64)
        n = int(private.sum())
        per_hour = _most_in_window(private, hour_window)
        per_day = _most_in_window(private, day_window)
    if steps_per_day_private is None:
        if spec.daily_target is not None:
            steps_per_day_private = spec.daily_target.steps_per_day_private
        elif mask is None:
            steps_per_day_private = _steps_in_window(24.0, step_h, 10 ** 9)
        else:
            steps_per_day_private = per_day
    extras = _pld_fields(spec, steps_per_day_private, delta, n_all - n)
    if n == 0:
        return _nothing_private(spec, n_all, delta, extras)
    windows = (
        f"windows: {per_hour} step(s) per hour and {per_day} per day (most steps of this "
        f"run inside any 1 h / 24 h window at {step_h:g} h per step)"
    )

    _enable_opendp()
    d_in = spec.sensitivity_kw
    if spec.mechanism == "laplace":
        step_pure = _cached_measurement("laplace", spec.scale_kw)
        eps_step = float(step_pure.map(d_in))
        step_zcdp = dp.c.make_pureDP_to_zCDP(step_pure)
        rho_step = float(step_zcdp.map(d_in))
        rho_run, eps_zcdp, how = _run_zcdp(step_zcdp, n, rho_step, delta, d_in)
        eps_pure = n * eps_step
        eps_approx = min(eps_zcdp, eps_pure)
        if not math.isfinite(eps_zcdp):
            chosen = "OpenDP's conversion overflowed, so basic composition is reported"
        elif eps_zcdp < eps_pure:
            chosen = "the zCDP figure is the smaller"
        else:
            chosen = "basic composition is the smaller here, so it is reported"
        method = (
            "Laplace mechanism, pure epsilon-DP per step (OpenDP make_laplace, privacy map "
            f"at sensitivity {d_in:g} kW). Per hour, per day and whole run (pure): basic "
            f"composition, epsilon x number of steps; {windows}. Whole run at delta "
            f"{delta:g}: each step as rho = epsilon^2/2 zCDP (OpenDP make_pureDP_to_zCDP), "
            f"{how}, converted to (epsilon, delta) by OpenDP make_zCDP_to_approxDP "
            f"(Canonne-Kamath-Steinke 2020) = {eps_zcdp:.6g}; reported as the minimum of "
            f"that and the basic-composition {eps_pure:.6g} ({chosen}). {_pld_method(extras)}"
        )
        return PrivacyAccounting(
            epsilon_per_step=eps_step,
            epsilon_per_hour=per_hour * eps_step,
            epsilon_per_day=per_day * eps_step,
            epsilon_run_pure=eps_pure,
            epsilon_run_approx=eps_approx,
            delta_run_approx=delta,
            delta_per_step=None,
            steps=n,
            steps_per_hour=per_hour,
            steps_per_day=per_day,
            method=method,
            rho_per_step=rho_step,
            rho_run=rho_run,
            **_protection_fields(eps_step),
            **extras,
        )

    assert spec.delta is not None  # enforced by PrivacySpec
    step_zcdp = _cached_measurement("gaussian", spec.scale_kw)
    rho_step = float(step_zcdp.map(d_in))
    eps_step = _approx_epsilon(step_zcdp, d_in, spec.delta)
    _, eps_hour, _ = _run_zcdp(step_zcdp, per_hour, rho_step, delta, d_in)
    _, eps_day, _ = _run_zcdp(step_zcdp, per_day, rho_step, delta, d_in)
    rho_run, eps_run, how = _run_zcdp(step_zcdp, n, rho_step, delta, d_in)
    if not all(math.isfinite(e) for e in (eps_step, eps_hour, eps_day, eps_run)):
        raise PrivacyParameterError(
            "epsilon",
            f"the run's zCDP budget rho = {rho_run:.6g} is beyond what OpenDP can convert "
            "to (epsilon, delta); lower epsilon or the number of steps",
        )
    method = (
        f"Gaussian mechanism, sigma = {spec.scale_kw:.6g} kW chosen so that one step is "
        f"(epsilon {spec.epsilon:g}, delta {spec.delta:g})-DP via zCDP: rho = "
        "Delta^2/(2 sigma^2) per step (OpenDP make_gaussian), converted by OpenDP "
        "make_zCDP_to_approxDP (Canonne-Kamath-Steinke 2020). Per hour, per day and whole "
        f"run: zCDP composition (whole run: {how}), each converted at delta {delta:g} "
        f"(not at the per-step delta); {windows}. No pure-DP figure exists for "
        f"the Gaussian mechanism (epsilon_run_pure is None). {_pld_method(extras)}"
    )
    return PrivacyAccounting(
        epsilon_per_step=eps_step,
        epsilon_per_hour=eps_hour,
        epsilon_per_day=eps_day,
        epsilon_run_pure=None,
        epsilon_run_approx=eps_run,
        delta_run_approx=delta,
        delta_per_step=spec.delta,
        steps=n,
        steps_per_hour=per_hour,
        steps_per_day=per_day,
        method=method,
        rho_per_step=rho_step,
        rho_run=rho_run,
        **_protection_fields(eps_step),
        **extras,
    )


def _most_in_window(private: npt.NDArray[np.int64], window_steps: int) -> int:
    """Most private steps inside any ``window_steps`` consecutive steps."""
    width = min(window_steps, private.size)
    sums = np.convolve(private, np.ones(width, dtype=np.int64), mode="valid")
    return int(sums.max(initial=0))


def step_mechanism(spec: PrivacySpec) -> Any:
    """The accountant's view of one step of ``spec``
    (:class:`dpflex.core.accounting.StepMechanism`)."""
    from dpflex.core.accounting import StepMechanism

    return StepMechanism(spec.mechanism, spec.scale_kw, spec.sensitivity_kw)


def _pld_fields(spec: PrivacySpec, steps_per_day_private: int, delta: float,
                public_steps: int) -> dict[str, Any]:
    from dpflex.core.accounting import guarantee_figures

    figures = guarantee_figures(step_mechanism(spec), steps_per_day_private, delta)
    return {
        "guarantee": figures,
        "epsilon_per_day_pld": figures["per_24h"]["epsilon_pld"],
        "steps_per_day_private": steps_per_day_private,
        "public_steps": public_steps,
        "daily_target": None if spec.daily_target is None else spec.daily_target.as_dict(),
    }


def _figure(value: float | None) -> str:
    return "none (too many steps)" if value is None else f"{value:.6g}"


def _pld_method(extras: dict[str, Any]) -> str:
    g = extras["guarantee"]
    public = extras["public_steps"]
    return (
        "Tight figures (guarantee): the privacy loss distribution of the step composed "
        "over 1 step, 24 hours, 30 and 365 days of "
        f"{g['steps_per_day_private']} private steps per day (Google dp-accounting, "
        f"pessimistic PLD) at delta {g['delta']:g}: per 24 h "
        f"{_figure(g['per_24h']['epsilon_pld'])} (basic composition "
        f"{_figure(g['per_24h']['epsilon_basic'])})."
        + (f" {public} public step(s) (sun more than 6 degrees below the horizon) are "
           "released as 0 without noise and spend nothing." if public else "")
    )


def _nothing_private(spec: PrivacySpec, n_all: int, delta: float,
                     extras: dict[str, Any]) -> PrivacyAccounting:
    """The accounting of a run whose every step is public: nothing is spent."""
    return PrivacyAccounting(
        epsilon_per_step=0.0, epsilon_per_hour=0.0, epsilon_per_day=0.0,
        epsilon_run_pure=0.0 if spec.mechanism == "laplace" else None,
        epsilon_run_approx=0.0, delta_run_approx=delta,
        delta_per_step=None if spec.mechanism == "laplace" else spec.delta,
        steps=n_all, steps_per_hour=0, steps_per_day=0,
        method=f"Every step of the run is public: nothing is spent. {_pld_method(extras)}",
        rho_per_step=0.0, rho_run=0.0, protection="private",
        protection_note="Every step is public: nothing about a household is released.",
        **extras)


@dataclass(frozen=True, kw_only=True)
class DailyTargetRequest:
    """A daily (epsilon, delta) target asked for instead of a per-step epsilon; the noise
    scale is fixed by :meth:`calibrate` once the private steps per 24 hours are known.

    Validated on construction (the same checks :func:`calibrated_spec` makes).
    """

    epsilon_per_day: float
    delta: float
    sensitivity_kw: float
    mechanism: str = "laplace"
    seed: int | None = None

    def __post_init__(self) -> None:
        from dpflex.core.accounting import (
            DELTA_PER_DAY_RANGE,
            EPSILON_PER_DAY_RANGE,
            target_number,
        )

        target_number("epsilon_per_day", self.epsilon_per_day, EPSILON_PER_DAY_RANGE)
        target_number("delta", self.delta, DELTA_PER_DAY_RANGE)
        _in_range("sensitivity_kw", self.sensitivity_kw, SENSITIVITY_KW_RANGE)
        if not isinstance(self.mechanism, str) or self.mechanism not in MECHANISMS:
            raise PrivacyParameterError(
                "mechanism", f"must be one of {', '.join(MECHANISMS)}, got {self.mechanism!r}")
        PrivacySpec(epsilon=1.0, sensitivity_kw=1.0, seed=self.seed)  # checks the seed

    def calibrate(self, steps_per_day_private: int) -> PrivacySpec:
        """The calibrated spec (:func:`calibrated_spec`); at least one step is counted."""
        return calibrated_spec(self.epsilon_per_day, self.delta, self.sensitivity_kw,
                               max(1, int(steps_per_day_private)),
                               mechanism=self.mechanism, seed=self.seed)


def calibrated_spec(
    epsilon_per_day: float, delta: float, sensitivity_kw: float, steps_per_day_private: int,
    *, mechanism: str = "laplace", seed: int | None = None,
) -> PrivacySpec:
    """The spec whose noise is the smallest meeting a daily (epsilon, delta) target over
    ``steps_per_day_private`` private steps per 24 hours
    (:func:`dpflex.core.accounting.calibrate_daily`).

    Laplace: ``epsilon = sensitivity_kw / b``. Gaussian: ``delta`` is the per-step delta
    too, and ``epsilon`` the step's epsilon at it by the zCDP conversion the per-step
    figures use.

    Raises
    ------
    PrivacyParameterError
        naming ``epsilon_per_day``, ``delta``, ``sensitivity_kw``, ``mechanism``,
        ``steps_per_day_private`` or ``seed``.
    """
    from dpflex.core.accounting import calibrate_daily

    if not isinstance(mechanism, str) or mechanism not in MECHANISMS:
        raise PrivacyParameterError(
            "mechanism", f"must be one of {', '.join(MECHANISMS)}, got {mechanism!r}")
    sensitivity = _in_range("sensitivity_kw", sensitivity_kw, SENSITIVITY_KW_RANGE)
    cal = calibrate_daily(epsilon_per_day, delta, sensitivity, steps_per_day_private,
                          mechanism)
    target = DailyTarget(
        epsilon_per_day=cal.epsilon_per_day, delta=cal.delta,
        steps_per_day_private=cal.steps_per_day_private,
        achieved_epsilon_per_day=cal.achieved_epsilon_per_day,
        basic_epsilon_per_day=cal.basic_epsilon_per_day)
    if mechanism == "laplace":
        epsilon = sensitivity / cal.noise_scale_kw
    else:
        _enable_opendp()
        rho = sensitivity ** 2 / (2.0 * cal.noise_scale_kw ** 2)
        epsilon = _zcdp_epsilon(rho, cal.delta, sensitivity)
    try:
        return PrivacySpec(mechanism=mechanism, epsilon=epsilon, sensitivity_kw=sensitivity,
                           delta=cal.delta, seed=seed, noise_scale_kw=cal.noise_scale_kw,
                           daily_target=target)
    except PrivacyParameterError as err:
        if err.parameter in ("epsilon", "noise_scale_kw"):
            raise PrivacyParameterError(
                "epsilon_per_day", f"{cal.epsilon_per_day:g} calibrates to a noise scale "
                f"of {cal.noise_scale_kw:g} kW (per-step epsilon {epsilon:g}): {err.detail}"
            ) from err
        raise


def spec_record(spec: PrivacySpec) -> dict[str, Any]:
    """The privacy settings as stored and exported: the spec's fields and what they imply
    (``scale_kw``, ``seeded``, ``library``); a calibrated spec carries its
    ``noise_scale_kw`` and ``daily_target`` (read back by
    ``dpflex.storage.records.PRIVACY``)."""
    return {
        "mechanism": spec.mechanism,
        "epsilon": spec.epsilon,
        "sensitivity_kw": spec.sensitivity_kw,
        "delta": spec.delta,
        "seed": spec.seed,
        "seeded": spec.seeded,
        "scale_kw": spec.scale_kw,
        "library": spec.library,
        "noise_scale_kw": spec.noise_scale_kw,
        "daily_target": None if spec.daily_target is None else spec.daily_target.as_dict(),
    }
