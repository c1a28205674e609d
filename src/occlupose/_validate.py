"""Small validators shared by the fronts of the kernels and the readers."""

from __future__ import annotations

import numpy as np


def check_float_depth(depth: np.ndarray, what: str = "depth") -> None:
    """Raise ``ValueError`` when a float depth image holds NaN, infinite or negative values."""
    finite = np.isfinite(depth)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise ValueError(f"Expected finite {what} (0 = no reading), got {depth[tuple(bad)]} at pixel (row, col) {tuple(int(i) for i in bad)}")
    if (depth < 0).any():
        bad = np.argwhere(depth < 0)[0]
        raise ValueError(f"Expected non-negative {what} in metres (0 = no reading), got {float(depth[tuple(bad)])} at pixel (row, col) {tuple(int(i) for i in bad)}")
