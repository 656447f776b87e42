"""Figures are cached per object: a repeat does not draw again, a changed or
deleted object does not get a stale figure; the CSV exports stay at full resolution."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import update

from dpflex.api.routers import figures as figures_router
from dpflex.figures.downsample import MAX_POINTS_PER_TRACE
from dpflex.storage.models import ProfileRow
from service_support import (
    fleet_csv,
    profile_csv,
    run_body,
    upload_fleet,
    upload_profile,
    wait_for_status,
)


class Spy:
    def __init__(self, wrapped):
        self.wrapped, self.calls = wrapped, 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.wrapped(*args, **kwargs)


def _long_profile_csv(steps: int) -> str:
    t0 = datetime(2024, 7, 1, tzinfo=UTC)
    lines = ["timestamp,pv_kw,temp_outdoor_c,ghi_w_m2"]
    for k in range(steps):
        pv = 50.0 if k == steps // 2 else float(k % 7)
        lines.append(f"{(t0 + timedelta(minutes=k)).isoformat()},{pv},{20 + k % 5},{k % 900}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_a_long_profile_figure_is_downsampled_cached_and_its_csv_stays_whole(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    steps = 20_000
    profile = upload_profile(client, _long_profile_csv(steps)).json()
    spy = Spy(figures_router.profile_figure)
    monkeypatch.setattr(figures_router, "profile_figure", spy)
    url = f"/api/profiles/{profile['id']}/figure"
    first = client.get(url)
    assert first.status_code == 200, first.text
    pv = first.json()["figure"]["data"][0]
    assert len(pv["y"]) <= MAX_POINTS_PER_TRACE < steps
    assert max(pv["y"]) == 50.0 and pv["x"][-1] == "2024-07-14 21:19:00"
    again = client.get(url, headers={"accept-encoding": "gzip"})
    assert again.headers["content-encoding"] == "gzip" and again.json() == first.json()
    assert spy.calls == 1  # the repeat came from the cache
    csv_lines = client.get(f"/api/profiles/{profile['id']}.csv").text.splitlines()
    assert len(csv_lines) == steps + 1  # the export stays at full resolution

    # a row that changed (its content hash) is drawn again
    with client.app.state.db.write() as session:
        session.execute(
            update(ProfileRow)
            .where(ProfileRow.id == profile["id"])
            .values(sha256="0" * 64, name="renamed")
        )
    third = client.get(url)
    assert spy.calls == 2 and "renamed" in third.json()["figure"]["layout"]["title"]["text"]
    # a deleted profile is a 404, never a cached figure
    assert client.delete(f"/api/profiles/{profile['id']}").status_code == 204
    assert client.get(url).status_code == 404
    assert spy.calls == 2


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_run_figures_are_drawn_once_and_again_when_their_fleet_is_deleted(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    fleet = upload_fleet(client, fleet_csv(4)).json()
    profile = upload_profile(client, profile_csv(4)).json()
    run = client.post(
        "/api/runs", json=run_body(fleet["id"], profile["id"], control={"controller": "greedy"})
    ).json()
    assert wait_for_status(client, run["id"])["status"] == "succeeded"
    spy = Spy(figures_router.run_figure)
    monkeypatch.setattr(figures_router, "run_figure", spy)
    url = f"/api/runs/{run['id']}/figures"
    first = client.get(url).json()
    drawn = spy.calls
    assert drawn == len(first["figures"]) and first["band_from_fleet"] is True
    assert client.get(url).json() == first
    assert spy.calls == drawn  # cached
    assert client.delete(f"/api/fleets/{fleet['id']}").status_code == 204
    after = client.get(url).json()
    assert spy.calls == 2 * drawn and after["band_from_fleet"] is False


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_figures_requested_at_once_are_drawn_one_at_a_time_and_each_once(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    import threading
    import time
    from concurrent.futures import ThreadPoolExecutor

    from dpflex.storage.accounts import local_organisation_id

    ids = [upload_profile(client, profile_csv(3), name=f"p{k}").json()["id"] for k in range(2)]
    db = client.app.state.db
    with db.read() as session:
        org = local_organisation_id(session=session)
    drawing, most, calls = [0], [0], []
    lock = threading.Lock()
    real = figures_router.profile_figure

    def slow(*args, **kwargs):
        with lock:
            drawing[0] += 1
            most[0] = max(most[0], drawing[0])
            calls.append(kwargs["title"])
        time.sleep(0.2)  # overlap the requests if nothing keeps them apart
        try:
            return real(*args, **kwargs)
        finally:
            with lock:
                drawing[0] -= 1

    monkeypatch.setattr(figures_router, "profile_figure", slow)
    wanted = [ids[0], ids[1], ids[0], ids[1], ids[0], ids[1]]
    with ThreadPoolExecutor(max_workers=len(wanted)) as pool:
        bodies = list(
            pool.map(lambda pid: figures_router._profile_figure_json(db, pid, org), wanted)
        )
    assert most[0] == 1  # never two at once
    assert len(calls) == 2  # each profile drawn once; the others waited and found it cached
    assert bodies[0] == bodies[2] == bodies[4] and bodies[1] == bodies[3] == bodies[5]
