"""The one place where numba flags are set (STYLE: keep numba flags in one place)."""

from __future__ import annotations

import numba

#: Flags for serial kernels.
SERIAL = dict(cache=True, fastmath=True, nogil=True)
#: Flags for kernels that split their outer loop over threads with ``numba.prange``.
PARALLEL = dict(cache=True, fastmath=True, nogil=True, parallel=True)

#: Flags for kernels whose arithmetic must be NumPy's to the bit (no fastmath: no reassociation, no fused
#: multiply-add), e.g. the compiled filter stage, which must give the Python engine's particles.
STRICT_SERIAL = dict(cache=True, nogil=True)
STRICT_PARALLEL = dict(cache=True, nogil=True, parallel=True)

njit_serial = numba.njit(**SERIAL)
njit_parallel = numba.njit(**PARALLEL)
njit_strict_serial = numba.njit(**STRICT_SERIAL)
njit_strict_parallel = numba.njit(**STRICT_PARALLEL)
prange = numba.prange
