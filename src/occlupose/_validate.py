"""Small validators shared by the fronts of the kernels and the readers."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np


def read_toml(path, error: type[Exception], what: str) -> dict:
    """Parse a TOML file; a missing or invalid file raises ``error`` naming the file and ``what`` it is.

    ``ValueError`` is caught too: tomllib raises a plain one for integers of more than 4300 digits.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(f"{path}: {what} not found") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, ValueError) as exc:
        raise error(f"{path}: not valid TOML ({exc})") from None


def check_float_depth(depth: np.ndarray, what: str = "depth") -> None:
    """Raise ``ValueError`` when a float depth image holds NaN, infinite or negative values."""
    finite = np.isfinite(depth)
    if not finite.all():
        bad = np.argwhere(~finite)[0]
        raise ValueError(f"Expected finite {what} (0 = no reading), got {depth[tuple(bad)]} at pixel (row, col) {tuple(int(i) for i in bad)}")
    if (depth < 0).any():
        bad = np.argwhere(depth < 0)[0]
        raise ValueError(f"Expected non-negative {what} in metres (0 = no reading), got {float(depth[tuple(bad)])} at pixel (row, col) {tuple(int(i) for i in bad)}")
