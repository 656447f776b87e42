"""The deadband thermostat a unit returns to when it hears no valid command (docs/live.md,
Deciding step k): its set-point is the middle of the comfort band and its deadband the band
itself. A cooling unit switches ON above ``temp_max_c``, OFF below ``temp_min_c``, and
holds its state inside the band."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

BoolArray = npt.NDArray[np.bool_]
Int8Array = npt.NDArray[np.int8]


def thermostat_on(temp_c: npt.ArrayLike, held_on: npt.ArrayLike, temp_min_c: npt.ArrayLike,
                  temp_max_c: npt.ArrayLike) -> Int8Array:
    """The state (0/1) each unit's thermostat chooses at a step's start from its indoor
    temperature ``temp_c`` [°C] and the state it held until then."""
    t = np.asarray(temp_c, dtype=np.float64)
    held = np.asarray(held_on).astype(bool)
    on = np.where(t > np.asarray(temp_max_c), True,
                  np.where(t < np.asarray(temp_min_c), False, held))
    return on.astype(np.int8)
