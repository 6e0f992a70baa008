"""Small dense tensor helpers vectorised over a leading axis (faster than LAPACK per 3x3)."""
from __future__ import annotations

import numpy as np


def det_inv3(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Determinants (n,) and inverses (n, 3, 3) of the 3x3 matrices ``A`` (n, 3, 3), by cofactors."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    co = np.empty_like(A)
    co[:, 0, 0] = e * i - f * h
    co[:, 0, 1] = c * h - b * i
    co[:, 0, 2] = b * f - c * e
    co[:, 1, 0] = f * g - d * i
    co[:, 1, 1] = a * i - c * g
    co[:, 1, 2] = c * d - a * f
    co[:, 2, 0] = d * h - e * g
    co[:, 2, 1] = b * g - a * h
    co[:, 2, 2] = a * e - b * d
    det = a * co[:, 0, 0] + b * co[:, 1, 0] + c * co[:, 2, 0]
    return det, co / det[:, None, None]
