"""OpenCV's bundled BLAS on one thread for processes that track seams.

The OpenCV wheel bundles its own OpenBLAS, which ``cv2.gemm`` (the HOG and LBP window scores)
uses. For these small products its second thread does no useful work; worse, OpenBLAS's worker
threads spin for milliseconds after each call before they sleep. At 100 frames/s, with the
pipeline idle between frames, that spinning took the CPU from the pipeline and the link on a
loaded 2-core machine: whole-process CPU per tracked frame 11.3 ms with it, 5.0 ms with OpenCV's
BLAS on one thread (``bench link``; a single gemm call: process CPU 2.2 ms against 0.14 ms of the
calling thread). Switching it to one thread around each frame and back does not help: changing
the thread count keeps the workers spinning. So ``use_one_cv_blas_thread()`` sets it once for
the process (``SeamPipeline`` calls it): **a process-wide setting** that affects only OpenCV's
own BLAS-backed functions (gemm, solve, SVD...), not numpy's or SciPy's BLAS. Without
``threadpoolctl`` it does nothing.
"""
from __future__ import annotations

import threading

_lock = threading.Lock()
_done = False


def _opencv_blas() -> list:
    try:
        from threadpoolctl import ThreadpoolController

        return [lib for lib in ThreadpoolController().lib_controllers
                if getattr(lib, "internal_api", "") == "openblas" and "opencv" in str(lib.filepath).lower()]
    except Exception:  # noqa: BLE001 - threadpoolctl missing or failing: leave BLAS as it is
        return []


def use_one_cv_blas_thread() -> bool:
    """Put OpenCV's bundled OpenBLAS on one thread (once per process). True when it is set.

    The library is found with threadpoolctl and set through its own ``openblas_set_num_threads``
    (ctypes on the already loaded library): threadpoolctl's ``set_num_threads`` silently ignores
    callers other than the first thread that used it, and pipelines run in threads that come and
    go."""
    global _done
    with _lock:
        if not _done:
            import ctypes

            import cv2  # noqa: F401 - the library must be loaded to be found

            for lib in _opencv_blas():
                try:
                    ctypes.CDLL(str(lib.filepath)).openblas_set_num_threads(1)
                except (OSError, AttributeError):
                    pass
            _done = True
    return cv_blas_threads() in (1, None)


def cv_blas_threads() -> int | None:
    """Threads of OpenCV's bundled OpenBLAS now (None when it cannot be seen)."""
    libs = _opencv_blas()
    return libs[0].get_num_threads() if libs else None
