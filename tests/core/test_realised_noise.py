"""Tests of the realised-noise audit against hand-computed values."""

from __future__ import annotations

import math

import pytest
from numpy.testing import assert_allclose

from dpflex.core.errors import InvalidParameterError
from dpflex.core.realised_noise import SCOPE_SENTENCE, realised_noise_audit


def test_the_audit_is_the_grid_signal_against_the_sampled_noise() -> None:
    pv = [10.0, 12.0, 8.0, 0.0]
    reference = [7.0, 15.0, 8.5, -2.0]   # sampled noise 3, -3, -0.5, 2
    fleet = [5.6, 16.8, 11.2, 0.0]       # grid sees 4.4, -4.8, -3.2, 0
    audit = realised_noise_audit(pv, reference, fleet)
    assert_allclose(audit.sampled_noise_kw, [3.0, -3.0, -0.5, 2.0])
    assert_allclose(audit.realised_noise_kw, [4.4, -4.8, -3.2, 0.0])
    assert_allclose(audit.departure_kw, [1.4, -1.8, -2.7, -2.0], atol=1e-12)
    assert audit.steps == 4
    assert_allclose(audit.rms_departure_kw, math.sqrt((1.96 + 3.24 + 7.29 + 4.0) / 4))
    assert_allclose(audit.mean_departure_kw, (1.4 - 1.8 - 2.7 - 2.0) / 4)
    assert_allclose(audit.max_abs_departure_kw, 2.7)
    assert_allclose(audit.rms_sampled_noise_kw, math.sqrt((9 + 9 + 0.25 + 4) / 4))
    assert audit.correlation is not None and 0.5 < audit.correlation <= 1.0
    assert audit.figures()["rms_departure_kw"] == audit.rms_departure_kw


def test_perfect_tracking_realises_exactly_the_sampled_noise() -> None:
    audit = realised_noise_audit([5.0, 6.0, 7.0], [4.0, 7.5, 6.0], [4.0, 7.5, 6.0])
    assert_allclose(audit.departure_kw, 0.0)
    assert audit.rms_departure_kw == 0.0
    assert_allclose(audit.correlation, 1.0)


def test_missing_steps_are_left_out_and_mismatched_vectors_refused() -> None:
    audit = realised_noise_audit([5.0, None, 7.0], [4.0, 1.0, 6.0], [4.5, 1.0, 6.0])
    assert audit.steps == 2
    assert_allclose(audit.rms_departure_kw, math.sqrt(0.25 / 2))
    with pytest.raises(InvalidParameterError, match="3, 3 and 2 steps"):
        realised_noise_audit([1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0])


def test_the_scope_sentence_says_only_the_reference_is_covered() -> None:
    assert SCOPE_SENTENCE.startswith("Only the released reference carries")
    assert "tracking error" in SCOPE_SENTENCE
