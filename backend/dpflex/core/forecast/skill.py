"""Forecast error per lead step (docs/forecasts.md)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def forecast_error_by_lead(
    forecast_kw: npt.ArrayLike, actual_kw: npt.ArrayLike, persistence_kw: npt.ArrayLike,
    peak_kw: float,
) -> list[dict[str, Any]]:
    """MAE, RMSE [kW], nMAE (MAE / ``peak_kw``) and skill = 1 - MAE / MAE_persistence per
    lead h, over the origins k whose target k + h lies in the run.

    Parameters
    ----------
    forecast_kw : (K, H) forecast issued at step k for step k + h (nan where none)
    actual_kw : (K,) actuals
    persistence_kw : (K,) last measured value before step k (the persistence forecast of
        every lead issued at k); nan where nothing was measured yet
    peak_kw : PV peak of the profile [kW]
    """
    fc = np.asarray(forecast_kw, dtype=np.float64)
    act = np.asarray(actual_kw, dtype=np.float64)
    pers = np.asarray(persistence_kw, dtype=np.float64)
    n_steps, horizon = fc.shape
    out: list[dict[str, Any]] = []
    for h in range(horizon):
        origins = np.arange(n_steps - h)
        f = fc[origins, h]
        a = act[origins + h]
        p = pers[origins]
        ok = np.isfinite(f) & np.isfinite(p)
        if not ok.any():
            out.append({"lead_steps": h, "n": 0, "mae_kw": None, "rmse_kw": None,
                        "nmae": None, "mae_persistence_kw": None, "skill": None})
            continue
        err = f[ok] - a[ok]
        mae = float(np.mean(np.abs(err)))
        mae_p = float(np.mean(np.abs(p[ok] - a[ok])))
        out.append({
            "lead_steps": h, "n": int(ok.sum()), "mae_kw": mae,
            "rmse_kw": float(np.sqrt(np.mean(err**2))),
            "nmae": mae / peak_kw if peak_kw > 0 else None,
            "mae_persistence_kw": mae_p,
            "skill": 1.0 - mae / mae_p if mae_p > 0 else None,
        })
    return out
