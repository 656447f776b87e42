"""Releases and ledgers -> response bodies: a release as its organisation sees it, a PV
source's privacy ledger (docs/privacy.md, Ledger)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from dpflex.figures.ledger import LedgerMark, ledger_figure
from dpflex.services import releases as service

from .release_schemas import ReleaseOut


def release_out(row: service.ReleaseRecord, source_name: str) -> ReleaseOut:
    return ReleaseOut(
        id=row.id,
        run_id=row.run_id,
        profile_id=row.profile_id,
        pv_source_id=row.pv_source_id,
        pv_source=source_name,
        created_at=row.created_at,
        created_by=row.created_by_actor,
        revoked_at=row.revoked_at,
        active=row.revoked_at is None,
        mechanism=row.mechanism,
        steps=row.steps,
        t_step_h=row.t_step_h,
        start=row.timestamps[0] if row.timestamps else "",
        end=row.timestamps[-1] if row.timestamps else "",
        epsilon_per_step=row.epsilon_per_step,
        rho_per_step=row.rho_per_step,
        delta_per_step=row.delta_per_step,
        epsilon_per_day_spent=row.epsilon_per_day,
        new_instants=row.new_instants,
        spend=dict(row.spend),
        privacy=dict(row.privacy),
    )


def ledger_body(ledger: service.SourceLedger) -> dict[str, Any]:
    """A source's ledger as the API shows it: the budget, the releases, the composed
    epsilon of each 24-hour window (PLD and basic) and the chart."""
    windows, rows, source = ledger.windows, ledger.releases, ledger.source
    starts = [t.isoformat() for t in windows.starts]
    marks = [
        LedgerMark(
            label=f"release {r.id}" + (f" (run {r.run_id})" if r.run_id else ""),
            first_step=r.timestamps[0],
            last_step=r.timestamps[-1],
            epsilon_per_step=r.epsilon_per_step,
            epsilon_per_day=r.epsilon_per_day,
            mechanism=r.mechanism,
            revoked=r.revoked_at is not None,
        )
        for r in rows
    ]
    cap = ledger.org.privacy_budget_epsilon_per_day

    def finite(values: Any) -> list[float | None]:
        return [float(v) if math.isfinite(v) else None for v in values]

    most = windows.epsilon_max
    return {
        "pv_source": {"id": source.id, "name": source.name,
                      "sensitivity_kw": source.sensitivity_kw},
        "budget": service.budget_out(ledger.org),
        "releases": [release_out(r, source.name).model_dump(mode="json") for r in rows],
        "windows": {"window_start": starts, "epsilon": finite(windows.epsilon),
                    "epsilon_basic": finite(windows.epsilon_basic),
                    "spends": [int(n) for n in windows.spends]},
        "epsilon_max_window": most if math.isfinite(most) else None,
        "epsilon_basic_max_window": (windows.epsilon_basic_max
                                     if math.isfinite(windows.epsilon_basic_max) else None),
        "epsilon_remaining_min": ledger.epsilon_remaining_min,
        "figure": ledger_figure(starts, np.nan_to_num(windows.epsilon), cap, marks),
    }
