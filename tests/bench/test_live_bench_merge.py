"""``dpflex bench live --merge``: sizes measured in separate runs live in one results file,
each with the settings of its own run; a size measured again replaces its entry, which
is kept under ``replaced``."""

from bench.live import merged


def _doc(hours, sizes, **entry):
    return {"machine": {"cpus": 2}, "settings": {"hours": hours, "sizes": sizes},
            "database": "sqlite", "total_wall_s": 10.0 * len(sizes),
            "sizes": {str(n): {"buildings": n, **entry} for n in sizes}}


def test_sizes_from_separate_runs_keep_their_own_settings():
    old = _doc(12, [100, 1000], note="old")
    new = _doc(24, [10000, 100], note="new")
    out = merged(old, new)
    assert list(out["sizes"]) == ["100", "1000", "10000"]
    assert out["sizes"]["1000"]["run"]["settings"]["hours"] == 12
    assert out["sizes"]["10000"]["run"]["settings"]["hours"] == 24
    assert out["sizes"]["100"]["note"] == "new"
    assert [(e["buildings"], e["note"]) for e in out["replaced"]] == [(100, "old")]
    assert out["replaced"][0]["run"]["settings"]["hours"] == 12
    assert "total_wall_s" not in out and out["settings"]["hours"] == 24


def test_an_entry_that_has_its_run_keeps_it():
    new = _doc(24, [10000])
    new["sizes"]["10000"]["run"] = {"settings": {"hours": 24, "sizes": [10000]},
                                    "load_1min": {"median": 3.0}}
    out = merged(_doc(12, [100]), new)
    assert out["sizes"]["10000"]["run"]["load_1min"] == {"median": 3.0}
    assert "replaced" not in out
