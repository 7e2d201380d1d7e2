"""Compiled kernels of the perception pipeline (numba, the default backend: omniform_env.backend).

As in :mod:`omniform_env.vision.kernels`: each kernel does what the NumPy code
beside it does, in the same floating-point operations in the same order and
precision, so the results are the same bit for bit (``tests/test_kernels.py``).
Only elementwise work is compiled: NumPy's sums and matrix products add in another
order than a loop would, so the reductions stay in NumPy.
"""

from __future__ import annotations

import numpy as np

from ..extras import require

numba = require("numba", "fast")

__all__ = ["flow_moments_into"]


@numba.njit(cache=True)
def flow_moments_into(x, y, fx, fy, half, one, inv_z, keep, out):  # pragma: no cover - compiled; tested
    """:func:`~.estimators._moments` elementwise: ``out (B, n, m, 6)`` float64 from ``(B, n, m)`` inputs.

    ``half, one, inv_z``: 0.5, 1 and 1 / Z_ground in the inputs' precision (NumPy
    rounds a Python scalar to the array's float32 the same way), so H is computed
    in that precision and the moments in float64 from its rounded entries.
    """
    B, n, m = x.shape
    for b in range(B):
        for i in range(n):
            for j in range(m):
                xx, yy = x[b, i, j], y[b, i, j]
                z = half * (xx * xx + yy * yy - one)
                q = z * inv_z
                s = q / (one + z)
                h00 = s * xx * xx - q
                h10 = s * xx * yy
                f0, f1 = np.float64(fx[b, i, j]), np.float64(fy[b, i, j])
                a, c = np.float64(h00), np.float64(h10)
                yv, xv = np.float64(yy), np.float64(xx)
                k = 1.0 if keep[b, i, j] else 0.0
                o = out[b, i, j]
                o[0] = (f0 * f0 + f1 * f1) * k
                o[1] = (a * f0 + c * f1) * k
                o[2] = (yv * f0 - xv * f1) * k
                o[3] = (a * a + c * c) * k
                o[4] = (a * yv - c * xv) * k
                o[5] = (yv * yv + xv * xv) * k
