"""Move blocking and the candidate sequences (docs/solver.md)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from brute_force import zoh_temperatures_c
from dpflex.core.sequences import (
    ComfortWeights,
    block_lengths,
    candidate_sequences,
    comfort_cost,
    penalised_band_exit_c,
    predict_temperatures_c,
)
from dpflex.core.thermal import DiscreteThermalModel
from factories import make_fleet


@pytest.mark.parametrize("max_blocks", range(2, 9))
def test_blocks_cover_the_horizon_keep_the_applied_step_free_and_never_shrink(max_blocks):
    for horizon in range(1, 49):
        blocks = block_lengths(horizon, max_blocks)
        assert sum(blocks) == horizon
        assert len(blocks) == min(horizon, max_blocks)
        assert blocks[0] == 1  # the applied step is a block of its own
        assert list(blocks) == sorted(blocks), (horizon, max_blocks, blocks)


def test_blocks_merge_the_latest_shortest_neighbours_first():
    assert block_lengths(1) == (1,)
    assert block_lengths(6, 3) == (1, 1, 4)
    assert block_lengths(8, 4) == (1, 1, 2, 4)
    assert block_lengths(16) == (1, 1, 2, 2, 2, 2, 2, 4)
    assert block_lengths(20, 5) == (1, 3, 4, 4, 8)


@pytest.mark.parametrize(("horizon", "max_blocks"), [(0, 8), (-1, 8), (6, 1), (6, 0)])
def test_block_lengths_reject_an_empty_horizon_or_fewer_than_two_blocks(horizon, max_blocks):
    with pytest.raises(ValueError, match=r"^horizon_steps must be >= 1 and max_blocks >= 2$"):
        block_lengths(horizon, max_blocks)


def test_two_blocks_are_enough_for_any_horizon():
    assert block_lengths(12, 2) == (1, 11)


def test_candidate_sequences_are_every_on_off_pattern_of_the_blocks():
    seqs = candidate_sequences(12, 4)
    assert block_lengths(12, 4) == (1, 3, 4, 4)
    assert seqs.shape == (16, 12)
    assert len({tuple(row) for row in seqs}) == 16
    np.testing.assert_array_equal(seqs[0], np.zeros(12))
    np.testing.assert_array_equal(seqs[-1], np.ones(12))
    # constant inside each block
    for start, stop in ((1, 4), (4, 8), (8, 12)):
        assert np.all(seqs[:, start:stop] == seqs[:, start:start + 1])


def test_cached_sequences_are_read_only_so_no_caller_can_change_them_for_the_next():
    seqs = candidate_sequences(6)
    with pytest.raises(ValueError):
        seqs[0, 0] = 1.0
    assert candidate_sequences(6) is seqs


def test_the_penalty_uses_each_buildings_own_band_and_setpoint():
    # two bands, [22.5, 23.5] and [20, 21]: building 0 ends 0.2 below then 0.3 above its
    # band, building 1 0.4 above then 0.1 below its own; below is charged only while ON
    fleet = replace(make_fleet(2), temp_min_c=np.array([22.5, 20.0]),
                    temp_max_c=np.array([23.5, 21.0]), temp_setpoint_c=np.array([23.0, 20.5]))
    model = DiscreteThermalModel.for_fleet(fleet, 0.5)
    seqs = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    temps = np.empty((2, 3, 2))
    temps[0], temps[1] = [22.3, 23.8], [21.4, 19.9]
    exits = penalised_band_exit_c(model, temps, seqs)
    np.testing.assert_allclose(exits[0], [[0.0, 0.3], [0.2, 0.3], [0.0, 0.3]], atol=1e-12)
    np.testing.assert_allclose(exits[1], [[0.4, 0.0], [0.4, 0.0], [0.4, 0.1]], atol=1e-12)
    w = ComfortWeights(comfort_weight_per_c2=2.0, penalty_per_c=10.0, penalty_per_c2=100.0)
    cost = comfort_cost(model, temps, w, seqs)

    def charge(x: float) -> float:
        return 10.0 * x + 100.0 * x**2

    sq0 = 2.0 * ((22.3 - 23.0) ** 2 + (23.8 - 23.0) ** 2)
    sq1 = 2.0 * ((21.4 - 20.5) ** 2 + (19.9 - 20.5) ** 2)
    np.testing.assert_allclose(cost[0], [sq0 + charge(0.3), sq0 + charge(0.3) + charge(0.2),
                                         sq0 + charge(0.3)], rtol=1e-12)
    np.testing.assert_allclose(cost[1], [sq1 + charge(0.4)] * 2 + [sq1 + charge(0.4)
                                                                   + charge(0.1)], rtol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_predicted_temperatures_and_comfort_cost_match_the_physics_written_out(seed):
    # every on/off plan of 4 steps, three buildings starting around the band, a warm sunny
    # then cool horizon: temperatures and the soft-band cost against tests/brute_force.py's
    # docs/model.md, Thermal model (zero-order hold) and Control problem (above always,
    # below only while ON)
    rng = np.random.default_rng(seed)
    fleet = make_fleet(3, seed=seed)
    fleet = replace(fleet, temp_min_c=np.array([22.5, 22.0, 23.0]),
                    temp_max_c=np.array([23.5, 23.2, 23.6]),
                    temp_setpoint_c=np.array([23.0, 22.6, 23.3]))
    t_step_h, horizon = 0.5, 4
    temp0 = rng.uniform(21.5, 24.5, 3)
    t_out, ghi = np.array([30.0, 26.0, 18.0, 14.0]), np.array([600.0, 300.0, 0.0, 0.0])
    model = DiscreteThermalModel.for_fleet(fleet, t_step_h)
    seqs = candidate_sequences(horizon)
    temps = predict_temperatures_c(model, temp0, model.drive_c(t_out, ghi), seqs)
    w = ComfortWeights(comfort_weight_per_c2=1.5, penalty_per_c=7.0, penalty_per_c2=30.0)
    cost = comfort_cost(model, temps, w, seqs)
    below_seen = above_seen = False
    for s, seq in enumerate(seqs):
        want = zoh_temperatures_c(fleet, temp0, np.repeat(seq[:, None], 3, axis=1), t_out, ghi,
                                  t_step_h)  # (H, N)
        np.testing.assert_allclose(temps[:, s, :], want.T, rtol=0, atol=1e-9)
        above = np.maximum(want - fleet.temp_max_c, 0.0)
        below = np.maximum(fleet.temp_min_c - want, 0.0)
        above_seen |= bool(above.any())
        below_seen |= bool((below * (1 - seq[:, None])).any() and (below * seq[:, None]).any())
        viol = above + below * seq[:, None]
        expected = (1.5 * ((want - fleet.temp_setpoint_c) ** 2).sum(0) + 7.0 * viol.sum(0)
                    + 30.0 * (viol**2).sum(0))
        np.testing.assert_allclose(cost[:, s], expected, rtol=1e-12, atol=1e-9)
    assert above_seen and below_seen  # both sides of the band, below both ON and OFF
