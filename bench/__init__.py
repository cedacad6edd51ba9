"""Benchmarks: `python -m bench` runs every bench_*.py module's main() (figures printed, no assertions)."""
from tribodyn.core.threads import one_blas_thread

# the issues' figures are for one core (the sweeps' workers pin themselves the same way):
# before any bench module loads numpy and its BLAS
one_blas_thread()
