"""Dynamics benchmark (figures, not assertions): periodic steady state at one mesh frequency (warm) and a
61-point uncoupled sweep 500-3500 Hz with continuation, at the default grid (256 positions per cycle)
and at the fast-test grid (64). Target: <= 0.2 s a point warm. Run: .venv/bin/python -m bench dynamics"""
from __future__ import annotations

import time

from tribodyn.core.config import Config, DynamicsOptions
from tribodyn.core.dynamics import solve_periodic
from tribodyn.core.sweep import run_sweep, sweep_frequencies, with_frequency


def main():
    t0 = time.perf_counter()
    solve_periodic(with_frequency(Config(), 2150.0))      # compile or load the numba cache
    print(f"first call (numba cache load or compile): {time.perf_counter() - t0:.2f} s")
    for n in (256, 64):
        cfg = Config(dynamics=DynamicsOptions(positions_per_cycle=n))
        for fm in (2150.0, 3000.0):
            c = with_frequency(cfg, fm)
            t = time.perf_counter()
            r = solve_periodic(c)
            dt = time.perf_counter() - t
            t = time.perf_counter()
            solve_periodic(c, initial_state=r)
            dt2 = time.perf_counter() - t
            print(f"n = {n:3d}  fm = {fm:6.0f} Hz  cold start {dt:.3f} s ({r.iterations} Newton it., "
                  f"{r.transient_periods} transient periods, {r.steps_per_cycle} RK4 steps/cycle); "
                  f"restart from the orbit {dt2:.4f} s")
        for d in ("up", "down"):
            f = sweep_frequencies(500.0, 3500.0, 50.0, d)
            t = time.perf_counter()
            sw = run_sweep(cfg, f)
            dt = time.perf_counter() - t
            bad = sum(not r["converged"] for r in sw.rows)
            print(f"n = {n:3d}  61-point sweep {d:4s}: {dt:.2f} s ({dt / len(f):.3f} s a point; {bad} not converged)")


if __name__ == "__main__":
    main()
