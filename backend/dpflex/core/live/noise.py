"""A live session's noise draws, drawn up front (docs/live.md, Deciding step k, 1 and 3).

The draws do not depend on the data, so a session draws the noise of all its K steps
before it starts, exactly as a run does (:func:`dpflex.core.privacy.release_reference_kw`
on the run's PV vector with its public-instant mask): the private steps take the
sampler's draws in order, the public ones none. With a seed the draws are numpy's
``default_rng(seed)`` ones, the same values for the same spec, seed and mask (and a
session planned longer draws the same first values: the generator's prefix property);
without, OpenDP's vetted sampler.

The session releases r_k = pv_k - n_k at a private step: bit for bit the run's released
reference pv_k + d_k (n_k = -d_k exactly), and 0 at a public one (n_k = 0). The run's
``noise_kw`` is pv_k - r_k, which differs from n_k by at most the rounding of pv_k + d_k.
"""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

import numpy as np
import numpy.typing as npt

from ..errors import PrivacyParameterError
from ..privacy import PrivacySpec, sample_noise_kw
from ..public_instants import public_instants

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def session_public(step_starts_utc: Sequence[datetime], t_step_h: float,
                   location: tuple[float, float] | None) -> BoolArray | None:
    """The public-instant mask of the session's steps (the run path's rule,
    :func:`dpflex.core.public_instants.public_instants`); None without a location (every
    step private)."""
    if location is None:
        return None
    lat, lon = location
    return public_instants(step_starts_utc, lat, lon, t_step_h=t_step_h)


def session_noise_kw(spec: PrivacySpec, public: npt.ArrayLike | None, steps: int | None = None
                     ) -> FloatArray:
    """(K,) the session's noise n_k [kW]: the sampler's draws at the private steps (in
    order), 0 at the public ones.

    Parameters
    ----------
    spec : the privacy specification (its seed decides the sampler)
    public : (K,) True where the step is public; None: every step private (then
        ``steps`` gives K)
    """
    if public is None:
        if steps is None:
            raise PrivacyParameterError("steps", "needed when no public mask is given")
        mask = np.zeros(int(steps), dtype=bool)
    else:
        mask = np.asarray(public)
        if mask.ndim != 1 or mask.dtype != np.bool_:
            raise PrivacyParameterError("public", f"must be one bool per step, got "
                                                  f"{mask.dtype} of shape {mask.shape}")
        if steps is not None and mask.shape != (steps,):
            raise PrivacyParameterError("public", f"needs {steps} values, got {mask.shape}")
    noise = np.zeros(mask.shape[0], dtype=np.float64)
    noise[~mask] = sample_noise_kw(spec, int((~mask).sum()))
    noise.setflags(write=False)
    return noise
