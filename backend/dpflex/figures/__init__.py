"""Dashboard figures built server-side with plotly: plain dicts for ``Plotly.react``.

Builders take plain arrays (what a run stored) so that their content is tested in Python;
:mod:`dpflex.services.figures` loads those arrays through the storage repositories (the
figures never read the database).
"""

from .compare import CompareRow, compare_figure
from .profile import profile_figure, profile_title
from .run import (
    RUN_FIGURES,
    RunFigureInput,
    noise_density,
    noise_figure,
    run_figure,
    run_figures,
    solver_figure,
    temperature_figure,
    tracking_figure,
)

__all__ = [
    "RUN_FIGURES", "CompareRow", "RunFigureInput", "compare_figure", "noise_density",
    "noise_figure", "profile_figure", "profile_title", "run_figure", "run_figures", "solver_figure",
    "temperature_figure", "tracking_figure",
]
