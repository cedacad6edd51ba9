"""Coupled tribo-dynamic benchmark (issue 5): one point, the Fig. 5 sweep, parallel efficiency.

    python -m bench.bench_coupled [--quick]

Prints seconds for one coupled point (3000 Hz, Rq 0.66 um, default grids), then the Fig. 5 sweep
(500-3500 Hz in 100 Hz steps x 3 roughness) on all cores, and the parallel efficiency
sum(point times) / (workers * wall time). Targets: <= 15 s a point, sweep <= 10 min, >= 85 %.
"""
from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from tribodyn.core.config import Roughness, load_config
from tribodyn.core.coupling import solve_coupled
from tribodyn.core.study import coupled_point
from tribodyn.core.sweep import restart_state, run_sweep, sweep_frequencies, uncoupled_point, with_frequency


def _timed_point(cfg, seed):
    t = time.perf_counter()
    r = coupled_point(cfg, seed)
    return time.perf_counter() - t, r.converged, r.iterations


def main(argv=None):
    quick = "--quick" in (argv if argv is not None else sys.argv[1:])
    ov = {"ehl.grid_points": 256, "ehl.max_dx_m": 3e-6, "dynamics.positions_per_cycle": 64} if quick else {}
    base = load_config(None, ov)
    cfg = base.replace(roughness=Roughness.from_rq(0.66e-6))
    solve_coupled(with_frequency(cfg, 3000.0).replace(ehl=cfg.ehl))   # warm: numba caches, imports
    t = time.perf_counter()
    r = solve_coupled(with_frequency(cfg, 3000.0))
    t_point = time.perf_counter() - t
    print(f"one coupled point (3000 Hz, Rq 0.66 um, N = {cfg.ehl.grid_points}): {t_point:.2f} s, "
          f"{r.iterations} EHL iterations, residual {r.residual:.2e}, converged {r.converged} (target <= 15 s)")
    freqs = sweep_frequencies(500.0, 3500.0, 250.0 if quick else 100.0, "up")
    workers = os.cpu_count() or 1
    jobs = []
    for rq in (0.0, 0.3, 0.66):
        c = base.replace(roughness=Roughness.from_rq(rq * 1e-6))
        seeds = run_sweep(c, freqs, uncoupled_point).results
        jobs += [(with_frequency(c, f), restart_state(s)) for f, s in zip(freqs, seeds)]
    t = time.perf_counter()
    with ProcessPoolExecutor(workers) as pool:
        futs = [pool.submit(_timed_point, c, s) for c, s in jobs]
        out = []
        for i, f in enumerate(futs):
            out.append(f.result())
            sys.stderr.write(f"\r  {i + 1}/{len(jobs)} points"); sys.stderr.flush()
    wall = time.perf_counter() - t
    sys.stderr.write("\n")
    busy = sum(o[0] for o in out)
    print(f"Fig. 5 sweep: {len(jobs)} points in {wall:.1f} s wall on {workers} workers "
          f"({wall / 60:.2f} min; target <= 10 min); point times mean {np.mean([o[0] for o in out]):.2f} s, "
          f"max {max(o[0] for o in out):.2f} s; converged {sum(o[1] for o in out)}/{len(out)}")
    print(f"parallel efficiency: {busy / (workers * wall):.1%} (target >= 85 %)")


if __name__ == "__main__":
    main()
