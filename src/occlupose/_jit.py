"""The one place where numba flags are set (STYLE: keep numba flags in one place)."""

from __future__ import annotations

import numba

#: Flags for serial kernels.
SERIAL = dict(cache=True, fastmath=True, nogil=True)
#: Flags for kernels that split their outer loop over threads with ``numba.prange``.
PARALLEL = dict(cache=True, fastmath=True, nogil=True, parallel=True)

njit_serial = numba.njit(**SERIAL)
njit_parallel = numba.njit(**PARALLEL)
prange = numba.prange
