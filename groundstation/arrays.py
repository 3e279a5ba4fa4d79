"""Type aliases for the numpy arrays the numerics pass around (for mypy; nothing at run time).

Shapes are not part of the type: each annotation's comment or docstring gives them, with the
conventions of ``planning/``: ``N`` vehicles, ``K`` steps, samples ``k = 0..K``, axes last.
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

#: Positions, velocities, accelerations, distances, bounds: float64 everywhere.
FloatArray: TypeAlias = NDArray[np.float64]
#: Vehicle, step and row indices, and the pair-step keys (``np.intp``: int64 on 64-bit machines).
IntArray: TypeAlias = NDArray[np.intp]
#: Masks: which rows, control points or vehicles.
BoolArray: TypeAlias = NDArray[np.bool_]
