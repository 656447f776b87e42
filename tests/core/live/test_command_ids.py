"""Command ids and validity windows (docs/live.md, Deciding step k, 4)."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from dpflex.core.errors import InvalidParameterError
from dpflex.core.live.commands import command_id, command_window


def test_a_command_id_is_a_function_of_session_step_and_building():
    a = command_id(7, 12, "b001")
    assert a == command_id(7, 12, "b001")
    assert len(a) >= 16 and int(a, 16) >= 0
    ids = {command_id(s, k, b) for s in (1, 2, 12) for k in (0, 1, 2, 21)
           for b in ("b1", "b2", "b12", "b1\0", "é")}
    assert len(ids) == 3 * 4 * 5
    # no field bleeds into the next: (1, 21, ...) and (12, 1, ...) differ
    assert command_id(1, 21, "b") != command_id(12, 1, "b")
    assert command_id(1, 2, "1b") != command_id(1, 21, "b")


def test_a_command_id_is_stable_across_processes_and_versions():
    # recorded values: a step decided again, by any worker, sends the same ids (a
    # device may dedupe on them); a change of the encoding would change them
    assert command_id(1, 0, "b000") == "7612e6aab409afd8"
    assert command_id(7, 12, "b001") == "274dac23846298df"


@pytest.mark.parametrize("args", [(-1, 0, "b"), (1, -1, "b"), (1, 0, ""), (True, 0, "b")])
def test_bad_parts_are_refused(args):
    with pytest.raises(InvalidParameterError):
        command_id(*args)


def test_the_window_runs_from_t_k_to_the_steps_end_plus_the_ttl():
    t_k = datetime(2024, 7, 1, 12, 10, tzinfo=UTC)
    assert command_window(t_k, 1 / 6, 600) == (t_k, t_k + timedelta(minutes=20))
    assert command_window(t_k, 0.25, 0) == (t_k, t_k + timedelta(minutes=15))
    with pytest.raises(InvalidParameterError, match="command_ttl_s"):
        command_window(t_k, 0.25, -1)
