"""/api/runs/{id}/figures, /api/profiles/{id}/figure, /api/compare: Plotly figure JSON
for the dashboard, built server-side by :mod:`dpflex.figures`."""

from __future__ import annotations

import gzip
import json
import threading
import weakref
from collections import OrderedDict
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request, Response
from fastapi.responses import JSONResponse

from dpflex.figures import (
    RUN_FIGURES,
    CompareRow,
    compare_figure,
    profile_figure,
    profile_title,
    run_figure,
)
from dpflex.figures.live import live_tracking_figure, rmse_so_far_kw
from dpflex.services import figures as figure_service
from dpflex.services.compare import compare_runs
from dpflex.services.figures import run_privacy

from ..auth.dependencies import Reader
from ..deps import DbDep, ProfileId, RunId
from ..presenters import run_out
from ..schemas import ERROR_RESPONSES, MAX_ID

router = APIRouter(prefix="/api", tags=["figures"])

FigureName = Literal["tracking", "forecast", "temperatures", "noise", "solver"]
_FIGURE_RESPONSES: dict[int | str, dict[str, Any]] = {
    **ERROR_RESPONSES,
    200: {"description": "Plotly figures: `{data, layout}` for `Plotly.react`",
          "content": {"application/json": {}}},
}
MAX_COMPARE = 50
CACHED_FIGURES = 32


class _FigureCache:
    """The figure JSON of the last few runs and profiles viewed, raw and gzipped (at most
    ``maxsize`` of them, least recently used out first). A succeeded run's result never
    changes and run ids are never reused, so (database, run id, finished at, fleet still
    there) identifies its figures; a profile's are identified by (id, content hash,
    created at, name). Every figure is downsampled (:mod:`dpflex.figures.downsample`), so
    an entry is at most a few hundred kB whatever the size of the object."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = maxsize
        self._items: OrderedDict[tuple[Any, ...], tuple[bytes, bytes]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[Any, ...]) -> tuple[bytes, bytes] | None:
        with self._lock:
            item = self._items.get(key)
            if item is not None:
                self._items.move_to_end(key)
            return item

    def put(self, key: tuple[Any, ...], raw: bytes) -> tuple[bytes, bytes]:
        item = (raw, gzip.compress(raw, compresslevel=5))
        with self._lock:
            self._items[key] = item
            self._items.move_to_end(key)
            while len(self._items) > self.maxsize:
                self._items.popitem(last=False)
        return item


_CACHES: weakref.WeakKeyDictionary[object, _FigureCache] = weakref.WeakKeyDictionary()
_CACHES_LOCK = threading.Lock()


def _cache(db: object) -> _FigureCache:
    """The cache of this database handle's figures."""
    with _CACHES_LOCK:
        cache = _CACHES.get(db)
        if cache is None:
            cache = _CACHES[db] = _FigureCache(CACHED_FIGURES)
        return cache


def _figures_json(db: DbDep, run_id: int, organisation_id: int, names: tuple[str, ...]
                  ) -> tuple[bytes, bytes]:
    run = figure_service.figure_run(db, run_id, organisation_id)
    key = (run_id, str(run.finished_at), run.fleet_id, names)
    cached = _cache(db).get(key)
    if cached is not None:
        return cached
    data = figure_service.figure_input(db, run)
    body = {"run_id": run_id, "band_from_fleet": data.temp_min_c is not None,
            "figures": {name: run_figure(data, name) for name in names}}
    raw = json.dumps(body, allow_nan=False, separators=(",", ":")).encode()
    return _cache(db).put(key, raw)


def _json(request: Request, item: tuple[bytes, bytes]) -> Response:
    raw, packed = item
    if "gzip" in request.headers.get("accept-encoding", ""):
        return Response(packed, media_type="application/json",
                        headers={"content-encoding": "gzip", "vary": "accept-encoding"})
    return Response(raw, media_type="application/json", headers={"vary": "accept-encoding"})


@router.get("/runs/{run_id}/figures", responses=_FIGURE_RESPONSES,
            summary="Every figure of a succeeded run (tracking, forecast, temperatures, noise, "
                    "solver)")
def get_run_figures(run_id: RunId, principal: Reader, db: DbDep, request: Request) -> Response:
    return _json(request, _figures_json(db, run_id, principal.organisation_id, RUN_FIGURES))


@router.get("/runs/{run_id}/figures/{name}", responses=_FIGURE_RESPONSES,
            summary="One figure of a succeeded run")
def get_run_figure(run_id: RunId, name: Annotated[FigureName, Path()], principal: Reader,
                   db: DbDep) -> JSONResponse:
    raw, _ = _figures_json(db, run_id, principal.organisation_id, (name,))
    body = json.loads(raw)
    return JSONResponse({"run_id": run_id, "name": name, "figure": body["figures"][name]})


_DRAWING = threading.BoundedSemaphore(1)
"""One figure drawn at a time per process: a long profile's figure loads every step, so
three drawn at once would need three times the memory and crowd out every other request
(``/api/health`` among them) for no gain on a 2-core machine. A request waiting here
finds the figure cached when another request drew the same one meanwhile."""


def _profile_figure_json(db: DbDep, profile_id: int, organisation_id: int
                         ) -> tuple[bytes, bytes]:
    row = figure_service.figure_profile(db, profile_id, organisation_id)
    # a profile is never changed in place and ids are never reused; the content hash
    # and the stamp still make a row that did change draw again
    key = ("profile", profile_id, row.sha256, str(row.created_at), row.name)
    title = profile_title(row.name, row.steps, row.t_step_h * 60.0)
    cached = _cache(db).get(key)
    if cached is not None:
        return cached
    with _DRAWING:
        cached = _cache(db).get(key)
        if cached is not None:
            return cached
        stamps, pv, temp, ghi, base = figure_service.profile_series(db, profile_id)
        figure = profile_figure(stamps, pv, temp, ghi, base, title=title)
        raw = json.dumps({"profile_id": profile_id, "figure": figure}, allow_nan=False,
                         separators=(",", ":")).encode()
        return _cache(db).put(key, raw)


@router.get("/profiles/{profile_id}/figure", responses=_FIGURE_RESPONSES,
            summary="PV, outdoor temperature and irradiance of a profile (each line its "
                    "min/max envelope at screen resolution)")
def get_profile_figure(profile_id: ProfileId, principal: Reader, db: DbDep,
                       request: Request) -> Response:
    return _json(request, _profile_figure_json(db, profile_id, principal.organisation_id))


@router.get("/compare", responses=_FIGURE_RESPONSES,
            summary="Compare succeeded runs: RMSE and noise scale against epsilon")
def get_compare(
    principal: Reader,
    db: DbDep,
    run_ids: Annotated[list[Annotated[int, Query(ge=1, le=MAX_ID)]],
                       Query(min_length=1, max_length=MAX_COMPARE,
                             description="runs to compare (repeat: ?run_ids=1&run_ids=2)")],
) -> JSONResponse:
    compared = compare_runs(db, principal.organisation_id, run_ids)
    shared = compared.shared
    runs = [run_out(row) for row in compared.runs]
    privacy = [run_privacy(r) for r in compared.runs]
    rows = [CompareRow(
        run_id=r.id, epsilon=privacy[i].epsilon_sensitivity_kw()[0],
        scale_kw=privacy[i].drawn_scale_kw(), rmse_all_kw=shared.rmse_all_kw[i],
        rmse_inside_envelope_kw=shared.rmse_inside_envelope_kw[i],
        mechanism=privacy[i].mechanism,
        controller=str(r.control.get("controller", "")),
        forecaster=None if r.control.get("forecast") is None else str(r.control["forecast"]),
    ) for i, r in enumerate(runs)]
    return JSONResponse({
        "runs": [r.model_dump(mode="json") for r in runs],
        "shared_steps": {
            "steps": shared.steps,
            "first_step": shared.first_step.isoformat(),
            "last_step": shared.last_step.isoformat(),
            "all_steps_shared": shared.all_steps_shared,
            "per_run": [{"run_id": r.id, "steps": shared.steps_of_run[i],
                         "rmse_all_kw": shared.rmse_all_kw[i],
                         "rmse_inside_envelope_kw": shared.rmse_inside_envelope_kw[i],
                         "steps_inside_envelope": shared.steps_inside_envelope[i]}
                        for i, r in enumerate(runs)],
        },
        "figure": compare_figure(rows, shared_steps=shared.steps,
                                 all_steps_shared=shared.all_steps_shared)})


@router.get("/runs/{run_id}/live", responses=ERROR_RESPONSES,
            summary="The tracking of a run so far (reference vs fleet power up to the last "
                    "finished step), while it runs")
def get_run_live(run_id: RunId, principal: Reader, db: DbDep) -> JSONResponse:
    tracked = figure_service.live_tracking(db, run_id, principal.organisation_id)
    status, steps, live = tracked.status, tracked.steps, tracked.data
    empty: dict[str, Any] = {"timestamp": [], "reference_kw": [], "fleet_power_kw": [],
                             "pv_kw": [], "steps_done": 0, "run_end": None}
    data = live or empty
    done = int(data["steps_done"])
    figure = live_tracking_figure(
        data["timestamp"], data["reference_kw"], data["fleet_power_kw"], data["pv_kw"],
        step=done, steps=steps, run_end=data.get("run_end"), status=status)
    return JSONResponse({
        "run_id": run_id, "status": status, "steps_done": done, "steps": steps,
        "rmse_so_far_kw": rmse_so_far_kw(data["reference_kw"], data["fleet_power_kw"]),
        "timestamp": data["timestamp"], "reference_kw": data["reference_kw"],
        "fleet_power_kw": data["fleet_power_kw"], "pv_kw": data["pv_kw"], "figure": figure})
