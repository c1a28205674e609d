"""The one place where numba flags are set (STYLE: keep numba flags in one place), and where numba's on-disk
cache is kept honest across modules (:func:`drop_stale_cache`)."""

from __future__ import annotations

import hashlib
from pathlib import Path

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


def drop_stale_cache(module_file: str, dependencies) -> None:
    """Remove numba's cached machine code of the module ``module_file`` when the source of a module it calls
    into has changed since it was cached. Numba's cache checks a function's own source file only: a kernel
    that inlines a changed kernel from another module would load stale code (a crash, not a wrong number).
    ``dependencies``: the source files whose kernels ``module_file``'s kernels call. Call it at import, before any
    of the module's kernels runs. Where the folder is not writable numba caches elsewhere, and nothing is done."""
    source = Path(module_file)
    folder = source.parent / "__pycache__"
    digest = hashlib.sha256(b"".join(Path(d).read_bytes() for d in sorted(map(str, dependencies)))).hexdigest()
    stamp = folder / f"{source.stem}.dependencies"
    try:
        if stamp.read_text() == digest:
            return
    except OSError:
        pass
    try:
        for cached in list(folder.glob(f"{source.stem}.*.nbi")) + list(folder.glob(f"{source.stem}.*.nbc")):
            cached.unlink(missing_ok=True)
        folder.mkdir(exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        pass
