"""One receding-horizon step as a choice of one sequence per building (docs/model.md).

The data both the MIQP controller (:mod:`.mpc`) and the Lagrangian dual
(:mod:`.lagrangian`) work on, in a module of its own so that neither imports the other for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class ChoiceProblem:
    """One step as a choice of one sequence per building.

    seqs : (S, H) candidate sequences; building j under sequence s draws
        power_per_unit_kw[j] * seqs[s] [kW]
    cost : (N, S) comfort cost, shifted so that each building's minimum is 0; inf for
        sequences whose first step would cause an avoidable violation
    offset : Σ_j min_s comfort cost (paid by every plan)
    reference_kw : (H,), weights : (H,) w_t Q
    """

    seqs: np.ndarray
    power_per_unit_kw: FloatArray
    cost: FloatArray
    offset: float
    reference_kw: FloatArray
    weights: FloatArray

    def aggregate_kw(self, choice: IntArray) -> FloatArray:
        return np.asarray(self.power_per_unit_kw @ self.seqs[choice], dtype=np.float64)

    def objective(self, choice: IntArray) -> float:
        """Full objective (tracking + comfort incl. offset) of a choice."""
        err = self.aggregate_kw(choice) - self.reference_kw
        rows = np.arange(self.cost.shape[0])
        return float(self.weights @ err**2 + self.cost[rows, choice].sum() + self.offset)
