"""What a run's grain motion means: the deformation threshold and field distances."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Deformation occurred when the run's largest grain displacement reaches this
#: fraction of the grain diameter (the paper's 10 %: 0.2 mm for a = 1 mm).
DEFORMATION_FRACTION = 0.1


def deformation_threshold(radius: float) -> float:
    """The displacement that counts as deformation for grains of radius ``radius``, m."""
    return DEFORMATION_FRACTION * 2.0 * radius


def displacement_rmsd(u: FloatArray, v: FloatArray) -> float:
    """Root-mean-square distance between two displacement fields (N, 2), m."""
    return float(np.sqrt(np.mean(np.sum((u - v) ** 2, axis=1))))
