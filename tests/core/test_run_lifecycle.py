"""The run lifecycle: the moves between statuses, defined once (dpflex.core.run_lifecycle)
and checked by storage on every status update."""

from __future__ import annotations

import pytest

from dpflex.core.run_lifecycle import (
    ACTIVE_STATUSES,
    FINAL_STATUSES,
    MOVES,
    IllegalMoveError,
    RunStatus,
    check_move,
)


def test_the_ends_are_final_and_every_status_is_reached_from_queued():
    assert set(ACTIVE_STATUSES) | set(FINAL_STATUSES) == {s.value for s in RunStatus}
    assert not {source for source, _ in MOVES} & set(FINAL_STATUSES)
    reached, frontier = {"queued"}, ["queued"]
    while frontier:
        here = frontier.pop()
        for source, target in MOVES:
            if source == here and target not in reached:
                reached.add(target)
                frontier.append(target)
    assert reached == {s.value for s in RunStatus}


def test_the_moves_are_exactly_these():
    assert set(MOVES) == {("queued", "running"), ("queued", "cancelled"),
                          ("running", "succeeded"), ("running", "failed"),
                          ("running", "cancelled"), ("running", "queued")}
    assert all(MOVES.values())  # each says when it happens


@pytest.mark.parametrize("source, target", [
    ("succeeded", "running"), ("failed", "queued"), ("cancelled", "running"),
    ("queued", "succeeded"), ("queued", "failed"), ("running", "running"),
])
def test_a_move_not_listed_is_refused(source, target):
    with pytest.raises(IllegalMoveError, match=f"from '{source}' to '{target}'"):
        check_move(source, target)


@pytest.mark.parametrize("source, target", sorted(MOVES))
def test_a_listed_move_is_allowed(source, target):
    assert check_move(source, target) == source
