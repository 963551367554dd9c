"""Run slycot's small dense problems with one BLAS thread.

slycot wheels bundle their own OpenBLAS. On a loaded machine its threads make each 16-state ``sb10ad`` call
take 0.1-0.3 s instead of 1 ms (a gamma search makes dozens of calls), so the searches here pin it to one
thread and restore the previous setting afterwards. Silently does nothing with a slycot built otherwise.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
import threading

_lock = threading.RLock()  # re-entrant: hinfsyn runs inside mixsyn's single_thread()
_lib = None
_searched = False


def _openblas():
    global _lib, _searched
    if not _searched:
        _searched = True
        try:
            import slycot

            base = os.path.dirname(os.path.dirname(slycot.__file__))
            for path in sorted(glob.glob(os.path.join(base, "slycot.libs", "libscipy_openblas*.so*"))):
                lib = ctypes.CDLL(path)
                if hasattr(lib, "scipy_openblas_set_num_threads") and hasattr(lib, "scipy_openblas_get_num_threads"):
                    lib.scipy_openblas_get_num_threads.restype = ctypes.c_int
                    lib.scipy_openblas_set_num_threads.argtypes = [ctypes.c_int]
                    _lib = lib
                    break
        except (ImportError, OSError):
            _lib = None
    return _lib


@contextlib.contextmanager
def single_thread():
    """Context in which slycot's bundled OpenBLAS uses one thread."""
    lib = _openblas()
    if lib is None:
        yield
        return
    with _lock:
        before = lib.scipy_openblas_get_num_threads()
        lib.scipy_openblas_set_num_threads(1)
        try:
            yield
        finally:
            lib.scipy_openblas_set_num_threads(before)
