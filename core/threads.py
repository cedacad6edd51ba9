"""One BLAS thread per process (no numpy import here: it must run before numpy loads its BLAS)."""
from __future__ import annotations

import os

BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Ask for one BLAS thread unless the user set these variables (read by OpenBLAS when it loads)."""
    for name in BLAS_THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
