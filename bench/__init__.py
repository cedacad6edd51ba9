"""Benchmarks: `python -m bench` runs every bench_*.py module's main() (figures printed, no assertions)."""
import os

# the issues' figures are for one core (the sweeps' workers pin themselves the same way, core/study.py):
# set before any bench module loads numpy and its BLAS
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
