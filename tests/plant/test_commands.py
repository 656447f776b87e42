"""The command a unit holds over a step (docs/live.md, Deciding step k): the one valid over the
whole step, the latest issued of several; none, and the unit runs its thermostat."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest

from dpflex.plant.commands import Command, CommandBook, parse_instant

T0 = datetime(2024, 7, 1, 12, 0, tzinfo=UTC)
STEP = timedelta(minutes=10)


def _command(k: int, building: str, on: int, ttl: timedelta = STEP) -> Command:
    return Command(f"c{k}-{building}", building, on, T0 + k * STEP, T0 + (k + 1) * STEP + ttl)


def test_the_latest_command_valid_over_the_step_holds():
    book = CommandBook(["a", "b", "c"])
    assert book.add([_command(0, "a", 1), _command(0, "b", 1), _command(1, "a", 0)]) == 3
    on, commanded = book.valid_over(T0 + STEP, T0 + 2 * STEP)
    # a: step 1's command (issued last); b: step 0's, still valid until t_2; c: none
    assert on.tolist() == [0, 1, 0] and commanded.tolist() == [True, True, False]


def test_a_command_that_expires_inside_the_step_does_not_hold_it():
    book = CommandBook(["a"])
    book.add([_command(0, "a", 1, ttl=timedelta(minutes=5))])
    assert book.valid_over(T0, T0 + STEP)[1].tolist() == [True]
    assert book.valid_over(T0 + STEP, T0 + 2 * STEP)[1].tolist() == [False]


def test_a_command_valid_only_later_does_not_hold_an_earlier_step():
    book = CommandBook(["a"])
    book.add([_command(2, "a", 1)])
    assert book.valid_over(T0 + STEP, T0 + 2 * STEP)[1].tolist() == [False]


def test_a_repeated_command_is_heard_once_and_an_unknown_building_is_counted():
    book = CommandBook(["a"])
    assert book.add([_command(0, "a", 1)]) == 1
    assert book.add([_command(0, "a", 1), _command(0, "zz", 1)]) == 0
    assert book.unknown == 1


def test_expired_commands_are_forgotten():
    book = CommandBook(["a"])
    book.add([_command(0, "a", 1), _command(3, "a", 0)])
    book.forget_before(T0 + 3 * STEP)
    assert list(book.by_unit[0]) == [T0 + 3 * STEP]


def test_commands_read_from_the_apis_json():
    c = Command.from_json({"command_id": "ab12", "building_id": "b001", "hvac_on": 1,
                           "valid_from": "2024-07-01T12:00:00Z",
                           "valid_until": "2024-07-01T12:20:00+00:00"})
    assert c.valid_from == T0 and c.valid_until == T0 + 2 * STEP and c.hvac_on == 1
    with pytest.raises(ValueError, match="UTC offset"):
        parse_instant("2024-07-01T12:00:00")
