"""Coupled tribo-dynamic benchmark (issue 5): one point, the Fig. 5 sweep, parallel efficiency.

    python -m bench coupled                 # smooth surfaces, 256 EHL nodes, 64 positions a cycle
    TRIBODYN_BENCH_GRID=1024 TRIBODYN_BENCH_ROUGH=1 python -m bench coupled   # paper resolution, rough too

Prints seconds for one coupled point at 3000 Hz, then the Fig. 5 sweep (500-3500 Hz in 100 Hz
steps) on all cores, and the parallel efficiency sum(point times) / (workers * wall time).
Targets (issue 5, Rq 0.66 um at the paper's resolution): <= 15 s a point, the 3-roughness sweep
<= 10 min, efficiency >= 85 %. Rough surfaces are opt-in because a rough engagement at N = 1024
takes about 25 min today (Fischer-Burmeister: 0.15 s an EHL step, ~10000 steps at 3000 Hz;
issue 4); `python -m bench rough_point` times one rough point at that resolution (session 8: 3000 Hz
Rq 0.66 um converged in 2 feedbacks, 1356 s on one core).
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from tribodyn.core.config import Roughness, load_config
from tribodyn.core.coupling import solve_coupled
from tribodyn.core.study import coupled_point, default_executor
from tribodyn.core.sweep import restart_state, run_sweep, sweep_frequencies, uncoupled_point, with_frequency


def _timed_point(cfg, seed):
    t = time.perf_counter()
    r = coupled_point(cfg, seed)
    return time.perf_counter() - t, r.converged, r.iterations


def main(argv=None):
    grid = int(os.environ.get("TRIBODYN_BENCH_GRID", "256"))
    rough = os.environ.get("TRIBODYN_BENCH_ROUGH") == "1"
    ov = {"ehl.grid_points": grid, "dynamics.positions_per_cycle": 64 if grid < 1024 else 256}
    base = load_config(None, ov)
    rqs = (0.0, 0.3, 0.66) if rough else (0.0,)
    cfg = base.replace(roughness=Roughness.from_rq(rqs[-1] * 1e-6))
    solve_coupled(with_frequency(base, 2150.0))          # warm: numba caches, imports
    t = time.perf_counter()
    r = solve_coupled(with_frequency(cfg, 3000.0))
    t_point = time.perf_counter() - t
    print(f"one coupled point (3000 Hz, Rq {rqs[-1]} um, N = {grid}): {t_point:.2f} s, {r.iterations} EHL iterations, "
          f"residual {r.residual:.2e}, converged {r.converged} (target <= 15 s at Rq 0.66, N >= 1024)")
    freqs = sweep_frequencies(500.0, 3500.0, 100.0, "up")
    workers = os.cpu_count() or 1
    jobs = []
    for rq in rqs:
        c = base.replace(roughness=Roughness.from_rq(rq * 1e-6))
        seeds = run_sweep(c, freqs, uncoupled_point).results
        jobs += [(with_frequency(c, f), restart_state(s)) for f, s in zip(freqs, seeds)]
    t = time.perf_counter()
    with default_executor(workers) as pool:
        futs = [pool.submit(_timed_point, c, s) for c, s in jobs]
        out = []
        for i, f in enumerate(futs):
            out.append(f.result())
            sys.stderr.write(f"\r  {i + 1}/{len(jobs)} points"); sys.stderr.flush()
    wall = time.perf_counter() - t
    sys.stderr.write("\n")
    busy = sum(o[0] for o in out)
    print(f"Fig. 5 sweep ({len(rqs)} roughness x {len(freqs)} points = {len(jobs)}): {wall:.1f} s wall on {workers} "
          f"workers ({wall / 60:.2f} min; target <= 10 min for 3 x 31); point mean {np.mean([o[0] for o in out]):.2f} s, "
          f"max {max(o[0] for o in out):.2f} s; converged {sum(o[1] for o in out)}/{len(out)}")
    print(f"parallel efficiency: {busy / (workers * wall):.1%} (target >= 85 %)")


if __name__ == "__main__":
    main()
