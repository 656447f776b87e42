"""The session's noise draws are the run path's (services/run_execution.py releases a run
by release_reference_kw on its PV with the public-instant mask of its steps)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from dpflex.core.errors import PrivacyParameterError
from dpflex.core.live.noise import session_noise_kw, session_public
from dpflex.core.privacy import PrivacySpec, release_reference_kw
from dpflex.core.public_instants import public_instants

GOLDEN_CO = (39.742, -105.18)  # NREL's SERF
T_STEP_H = 1 / 6
STARTS = [datetime(2024, 7, 1, tzinfo=UTC) + timedelta(minutes=10 * k) for k in range(288)]


def _pv_kw() -> np.ndarray:
    rng = np.random.default_rng(5)
    hour = np.array([(t.hour - 7 + t.minute / 60) % 24 for t in STARTS])  # local solar-ish
    return np.clip(np.sin((hour - 6) / 12 * np.pi), 0, None) * 300 + rng.uniform(0, 3, 288)


SPECS = [PrivacySpec(epsilon=0.1, sensitivity_kw=3.0, seed=11),
         PrivacySpec(mechanism="gaussian", epsilon=0.5, delta=1e-6, sensitivity_kw=3.0, seed=3)]


@pytest.mark.parametrize("spec", SPECS, ids=["laplace", "gaussian"])
def test_seeded_draws_release_exactly_the_run_paths_reference(spec):
    public = session_public(STARTS, T_STEP_H, GOLDEN_CO)
    assert public is not None
    assert np.array_equal(public, public_instants(STARTS, *GOLDEN_CO, t_step_h=T_STEP_H))
    assert 0 < public.sum() < public.size  # nights and days
    pv = _pv_kw()
    run = release_reference_kw(spec, pv, public=public)
    noise = session_noise_kw(spec, public)
    private = ~public
    assert np.array_equal(pv[private] - noise[private], run.reference_kw[private])
    assert np.all(noise[public] == 0) and np.all(run.reference_kw[public] == 0)
    # the run's noise_kw is pv - reference: the same to the rounding of pv + draw
    np.testing.assert_allclose(noise[private], run.noise_kw[private], rtol=0,
                               atol=1e-12 * pv.max())
    assert np.all(noise[private] != 0)


@pytest.mark.parametrize("spec", SPECS, ids=["laplace", "gaussian"])
def test_a_longer_session_draws_the_same_first_values(spec):
    public = session_public(STARTS, T_STEP_H, GOLDEN_CO)
    assert public is not None
    short = session_noise_kw(spec, public[:150])
    long = session_noise_kw(spec, public)
    assert np.array_equal(long[:150], short)
    everything = session_noise_kw(spec, None, steps=288)
    assert np.array_equal(everything, session_noise_kw(spec, np.zeros(288, dtype=bool)))
    # the private steps take the draws in order
    assert np.array_equal(long[~public], everything[:int((~public).sum())])


def test_without_a_seed_the_opendp_sampler_draws_the_private_steps_only():
    spec = PrivacySpec(epsilon=0.1, sensitivity_kw=3.0)
    public = session_public(STARTS, T_STEP_H, GOLDEN_CO)
    assert public is not None
    a, b = session_noise_kw(spec, public), session_noise_kw(spec, public)
    assert np.all(a[public] == 0) and np.all(a[~public] != 0)
    assert not np.array_equal(a, b)  # fresh draws each time
    assert np.isfinite(a).all()


def test_the_mask_is_checked():
    spec = SPECS[0]
    with pytest.raises(PrivacyParameterError, match="public"):
        session_noise_kw(spec, np.zeros(4))
    with pytest.raises(PrivacyParameterError, match="steps"):
        session_noise_kw(spec, None)
    assert session_public(STARTS, T_STEP_H, None) is None
