"""What one run produced, as the exports (``dpflex.io.run_export``) and the worker read
it; made by :func:`dpflex.services.run_execution.execute_run`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dpflex.core.closed_loop import ClosedLoopResult
from dpflex.core.controllers import ControlSpec
from dpflex.core.fleet import Fleet
from dpflex.core.metrics import RunMetrics
from dpflex.core.privacy import NoiseRelease, PrivacyAccounting, PrivacySpec
from dpflex.core.profile import Profile


@dataclass(frozen=True, eq=False)
class RunOutput:
    """Everything a run produced; exports are written from this alone."""

    fleet: Fleet
    profile: Profile
    privacy: PrivacySpec
    control: ControlSpec
    release: NoiseRelease
    accounting: PrivacyAccounting
    result: ClosedLoopResult
    metrics: RunMetrics
    manifest: dict[str, Any]
    public: np.ndarray | None = None
    """One bool per step, True where the step was public (released as 0, no noise); None
    without a location."""
