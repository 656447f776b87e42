"""Move blocking and the candidate sequences (DOMAIN section 8)."""

from __future__ import annotations

import numpy as np
import pytest

from dpflex.core.sequences import block_lengths, candidate_sequences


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
