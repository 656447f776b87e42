"""The release figures: the public reference, the ledger and the realised-noise audit."""

from __future__ import annotations

import json

from numpy.testing import assert_allclose

from dpflex.core.realised_noise import SCOPE_SENTENCE, realised_noise_audit
from dpflex.figures.audit import realised_noise_figure
from dpflex.figures.ledger import LedgerMark, ledger_figure
from dpflex.figures.public import public_reference_figure

STAMPS = [f"2016-07-11T{h:02d}:00:00-05:00" for h in range(6)]
PV = [0.0, 3.2, 10.5, 18.1, 12.4, 4.0]
REF = [1.5, -2.0, 11.0, 20.25, 9.5, 6.0]
FLEET = [0.0, 0.0, 11.2, 16.8, 11.2, 5.6]


def test_the_public_figure_draws_only_the_reference_in_kw() -> None:
    fig = public_reference_figure(STAMPS, REF, mechanism="laplace", epsilon_per_step=0.1)
    assert len(fig["data"]) == 1
    trace = fig["data"][0]
    assert trace["y"] == REF
    assert trace["x"][0] == "2016-07-11 05:00:00"
    assert "kW" in trace["hovertemplate"]
    assert fig["layout"]["yaxis"]["title"]["text"] == "reference [kW]"
    assert fig["layout"]["xaxis"]["title"]["text"] == "time (UTC)"
    assert "ε = 0.1 per step" in fig["layout"]["title"]["text"]
    text = json.dumps(fig)
    for value in PV[1:] + FLEET[2:]:
        assert str(value) not in text


def test_the_ledger_figure_has_the_window_series_the_cap_and_one_mark_per_release() -> None:
    starts = ["2024-06-01T00:00:00+00:00", "2024-06-01T12:00:00+00:00",
              "2024-06-02T00:00:00+00:00"]
    marks = [LedgerMark("release 1 (run 4)", starts[0], starts[1], 0.1, 14.4, "laplace", False),
             LedgerMark("release 2 (run 5)", starts[1], starts[2], 0.2, 28.8, "laplace", True)]
    fig = ledger_figure(starts, [21.6, 36.0, 28.8], 40.0, marks)
    spent, cap, *rest = fig["data"]
    assert_allclose(spent["y"], [21.6, 36.0, 28.8])
    assert cap["y"] == [40.0, 40.0] and cap["x"] == ["2024-06-01 00:00:00", "2024-06-02 00:00:00"]
    assert [t["y"][0] for t in rest] == ["release 1 (run 4)", "release 2 (run 5)"]
    assert rest[0]["x"] == ["2024-06-01 00:00:00", "2024-06-01 12:00:00"]
    assert "revoked" in rest[1]["hovertemplate"] and "revoked" not in rest[0]["hovertemplate"]
    assert "28.8 [-] per day" in rest[1]["hovertemplate"]
    assert fig["layout"]["yaxis"]["title"]["text"] == "ε per 24 h [-]"


def test_the_ledger_figure_without_a_budget_says_so() -> None:
    fig = ledger_figure([], [], None, [])
    assert len(fig["data"]) == 1
    assert "no budget set" in json.dumps(fig["layout"]["annotations"])


def test_the_audit_figure_draws_sampled_realised_and_departure_with_the_scope() -> None:
    audit = realised_noise_audit(PV, REF, FLEET)
    fig = realised_noise_figure(STAMPS, audit)
    sampled, realised, departure = fig["data"]
    assert_allclose(sampled["y"], [p - r for p, r in zip(PV, REF, strict=True)], atol=1e-4)
    assert_allclose(realised["y"], [p - f for p, f in zip(PV, FLEET, strict=True)], atol=1e-4)
    assert_allclose(departure["y"], [r - f for r, f in zip(REF, FLEET, strict=True)], atol=1e-4)
    notes = " ".join(a["text"] for a in fig["layout"]["annotations"])
    assert SCOPE_SENTENCE.split(": ")[0] in notes
    assert "private" in fig["layout"]["title"]["text"]
