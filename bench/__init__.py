"""Benchmarks: `python -m bench` runs every bench_*.py module's main() (figures printed, no assertions)."""
