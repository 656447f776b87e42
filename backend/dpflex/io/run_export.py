"""Run exports in the docs/formats.md formats, written all-or-nothing."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pandas as pd

from dpflex.core.run_output import RunOutput

from .fleet_csv import fleet_to_csv
from .profile_csv import profile_to_csv

TIMESERIES_COLUMNS = (
    "timestamp", "step", "pv_kw", "noise_kw", "reference_kw", "fleet_power_kw",
    "envelope_min_kw", "envelope_max_kw", "tracking_error_kw",
)
BUILDINGS_COLUMNS = ("timestamp", "step", "building_id", "hvac_on", "temp_indoor_c")
FORECASTS_COLUMNS = ("issued_at", "step", "lead_steps", "pv_forecast_kw",
                     "temp_outdoor_forecast_c", "ghi_forecast_w_m2")
RUN_FILES = ("fleet.csv", "profile.csv", "timeseries.csv", "buildings.csv", "forecasts.csv",
             "manifest.json")
FLOAT_FORMAT = "%.12g"


def _stamps(output: RunOutput) -> list[str]:
    return [t.isoformat() for t in output.profile.timestamp]


def timeseries_columns(output: RunOutput) -> dict[str, Any]:
    """The columns of timeseries.csv, in order, as arrays (timestamps as ISO strings)."""
    r = output.result
    return {
        "timestamp": _stamps(output),
        "step": np.arange(r.steps),
        "pv_kw": output.profile.pv_kw,
        "noise_kw": output.release.noise_kw,
        "reference_kw": r.reference_kw,
        "fleet_power_kw": r.fleet_power_kw,
        "envelope_min_kw": r.envelope_min_kw,
        "envelope_max_kw": r.envelope_max_kw,
        "tracking_error_kw": r.tracking_error_kw,
    }


def timeseries_csv_from_columns(columns: Mapping[str, Any]) -> str:
    """timeseries.csv text from :func:`timeseries_columns`-shaped data."""
    frame = pd.DataFrame({c: columns[c] for c in TIMESERIES_COLUMNS})
    return str(frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))


def timeseries_csv(output: RunOutput) -> str:
    """timeseries.csv: one row per step."""
    return timeseries_csv_from_columns(timeseries_columns(output))


def iter_buildings_csv(
    timestamps: Sequence[str],
    building_ids: Sequence[str],
    hvac_on: npt.ArrayLike,
    temp_indoor_c: npt.ArrayLike,
) -> Iterator[str]:
    """buildings.csv (long format, step-major) as text chunks: the header, then one chunk
    per step. ``hvac_on`` is (K, N); ``temp_indoor_c`` (K, N) or (K + 1, N) (the final
    temperature is not exported)."""
    u = np.asarray(hvac_on)
    temps = np.asarray(temp_indoor_c, dtype=np.float64)
    ids = np.asarray(building_ids, dtype=object)
    n = len(ids)
    yield ",".join(BUILDINGS_COLUMNS) + "\n"
    for k in range(u.shape[0]):
        frame = pd.DataFrame(
            {
                "timestamp": [timestamps[k]] * n,
                "step": k,
                "building_id": ids,
                "hvac_on": u[k].astype(np.int8),
                "temp_indoor_c": temps[k],
            }
        )
        yield str(frame.to_csv(index=False, header=False, float_format=FLOAT_FORMAT,
                               lineterminator="\n"))


def _buildings_chunks(output: RunOutput) -> Iterator[str]:
    r = output.result
    return iter_buildings_csv(_stamps(output), output.fleet.building_id, r.hvac_on,
                              r.temp_indoor_c)


def buildings_csv(output: RunOutput) -> str:
    """buildings.csv: one row per building per step."""
    return "".join(_buildings_chunks(output))


def forecast_columns(output: RunOutput) -> dict[str, Any]:
    """The forecasts the controller was told, as (K, H) lists per variable (nan: none)."""
    rec = output.result.forecasts
    return {"pv_kw": rec.pv_kw, "temp_outdoor_c": rec.temp_outdoor_c,
            "ghi_w_m2": rec.ghi_w_m2}


def forecasts_csv_from_arrays(
    timestamps: Sequence[str], pv_kw: npt.ArrayLike, temp_outdoor_c: npt.ArrayLike,
    ghi_w_m2: npt.ArrayLike,
) -> str:
    """forecasts.csv: one row per target step and lead, issued at the start of step
    ``step - lead_steps`` (docs/forecasts.md). ``pv_kw`` etc. are (K, H): the forecast issued
    at step k for step k + h (nan where k + h is past the end)."""
    pv = np.asarray(pv_kw, dtype=np.float64)
    temp = np.asarray(temp_outdoor_c, dtype=np.float64)
    ghi = np.asarray(ghi_w_m2, dtype=np.float64)
    k, h = np.nonzero(np.isfinite(pv))
    order = np.lexsort((h, k))  # issue time, then lead
    k, h = k[order], h[order]
    frame = pd.DataFrame({
        "issued_at": np.asarray(timestamps, dtype=object)[k],
        "step": k + h,
        "lead_steps": h,
        "pv_forecast_kw": pv[k, h],
        "temp_outdoor_forecast_c": temp[k, h],
        "ghi_forecast_w_m2": ghi[k, h],
    })
    return str(frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n"))


def forecasts_csv(output: RunOutput) -> str:
    """forecasts.csv of a run: what the controller knew, step by step."""
    cols = forecast_columns(output)
    return forecasts_csv_from_arrays(_stamps(output), cols["pv_kw"], cols["temp_outdoor_c"],
                                     cols["ghi_w_m2"])


def manifest_json(output: RunOutput) -> str:
    return json.dumps(output.manifest, indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_run_dir(output: RunOutput, out_dir: str | os.PathLike[str]) -> Path:
    """Write the run files (RUN_FILES) into ``out_dir`` atomically.

    Files go to a temporary sibling folder that is renamed into place at the end, so a
    crash or an error leaves either no folder or a complete one. An existing ``out_dir``
    is replaced only if it is empty or holds a previous dpflex run (a manifest.json).
    """
    target = Path(out_dir)
    if target.exists():
        if not target.is_dir():
            raise FileExistsError(f"{target} exists and is not a folder")
        entries = {p.name for p in target.iterdir()}
        if entries and "manifest.json" not in entries:
            raise FileExistsError(f"{target} is not empty and holds no dpflex run")
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        tmp.chmod(0o755)  # mkdtemp makes it private; a run folder is an ordinary folder
        (tmp / "fleet.csv").write_text(fleet_to_csv(output.fleet), encoding="utf-8")
        (tmp / "profile.csv").write_text(profile_to_csv(output.profile), encoding="utf-8")
        (tmp / "timeseries.csv").write_text(timeseries_csv(output), encoding="utf-8")
        with open(tmp / "buildings.csv", "w", encoding="utf-8", newline="") as fh:
            fh.writelines(_buildings_chunks(output))
        (tmp / "forecasts.csv").write_text(forecasts_csv(output), encoding="utf-8")
        (tmp / "manifest.json").write_text(manifest_json(output), encoding="utf-8")
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
            os.replace(target, old / target.name)
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return target
