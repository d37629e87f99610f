"""numba's njit for the simulator's and the task's scalar kernels, cached on disk where numba can.

numba keeps compiled kernels beside the source (`__pycache__`) or in the user's cache directory. Where
neither is writable (a read-only install with no writable home, and no NUMBA_CACHE_DIR), `cache=True`
fails at import; the kernels are then compiled in memory in each process instead (about 1.5 s), with
one warning that says how to keep them.
"""

from __future__ import annotations

import warnings

import numba

_warned = False


def kernel(fn):
    """`@numba.njit(cache=True, nogil=True)`, or without the disk cache where numba has nowhere to write it."""
    global _warned
    try:
        return numba.njit(cache=True, nogil=True)(fn)
    except RuntimeError as err:
        if "no locator available" not in str(err):
            raise
    if not _warned:
        _warned = True
        warnings.warn("numba finds no writable cache directory, so swarm_mj's kernels compile in each process "
                      "(about 1.5 s); set NUMBA_CACHE_DIR to a writable directory to keep them", stacklevel=2)
    return numba.njit(nogil=True)(fn)
