"""Coupled sweeps over mesh frequency on any concurrent.futures.Executor.

The up/down continuation runs first, sequentially, on the cheap uncoupled dynamics
(`core.sweep.run_sweep`): each point's periodic state seeds the next, so jumps and hysteresis
follow the sweep direction. The coupled points then run independently from those seeds on
whatever executor is given (a process pool by default; a Dask `distributed` cluster through
`dask_executor`). The numbers therefore do not depend on the executor, the number of workers or
the order in which points finish.
"""
from __future__ import annotations

import multiprocessing
import os
from dataclasses import dataclass
from concurrent.futures import Executor, ProcessPoolExecutor

import numpy as np

from .config import Config
from .coupling import solve_coupled
from .threads import BLAS_THREAD_VARIABLES, one_blas_thread  # noqa: F401 (BLAS_THREAD_VARIABLES: for callers)
from .errors import ConvergenceError, InputError
from .sweep import SweepResult, restart_state, run_sweep, uncoupled_point, with_frequency


@dataclass(frozen=True)
class FailedPoint:
    """A sweep point whose solve raised ConvergenceError: kept in the sweep, never marked converged."""
    config: Config
    error: str

    def summary(self) -> dict:
        nan = float("nan")
        return {"converged": False, "iterations": 0, "residual": nan, "error": self.error,
                "dte_rms_m": nan, "fby_rms_n": nan, "fbx_rms_n": nan, "cm_max_ns_per_m": nan, "contact_loss": nan,
                "mesh_frequency_hz": self.config.operating.mesh_frequency_hz, "coupled": True}


def coupled_point(cfg: Config, initial_state=None, keep_failures: bool = False):
    """One coupled operating point (module level, so process pools can pickle it). With
    keep_failures, an EHL or dynamics ConvergenceError becomes a FailedPoint instead of raising."""
    try:
        return solve_coupled(cfg, initial_state=initial_state)
    except ConvergenceError as exc:
        if not keep_failures:
            raise
        return FailedPoint(cfg, str(exc))


def default_executor(max_workers: int | None = None) -> Executor:
    """A process pool whose workers use one BLAS thread each (unless the user set these variables):
    the points already run in parallel, and multithreaded OpenBLAS in 2 workers on 2 cores made two
    rough feedbacks 40x slower (measured: 100 s instead of 2.4 s). Spawned, not forked, because
    OpenBLAS reads the variables when it loads; the workers inherit them from this process."""
    one_blas_thread()
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"))


def dask_executor(address: str) -> Executor:
    """A concurrent.futures Executor on a Dask cluster (optional extra `tribodyn[cluster]`)."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler", address, "an address, with the optional extra tribodyn[cluster] installed",
                         "distributed is not installed") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", address, "a reachable Dask scheduler address", str(exc)) from None
    return client.get_executor()


def coupled_sweep(cfg: Config, frequencies, executor: Executor | None = None, progress=None) -> SweepResult:
    """Coupled points at `frequencies` (in sweep order), seeded by the uncoupled continuation.
    progress(i, n, f_hz, result) is called as points complete, in sweep order. A point whose
    solver fails stays in the sweep as a FailedPoint (converged False, the error text)."""
    freqs = np.asarray(frequencies, dtype=float).ravel()
    seeds = run_sweep(cfg, freqs, uncoupled_point)
    direction = seeds.direction
    own = executor is None
    ex = executor or default_executor(min(len(freqs), os.cpu_count() or 1))
    try:
        futs = [ex.submit(coupled_point, with_frequency(cfg, f), restart_state(r), True)
                for f, r in zip(freqs, seeds.results)]
        results = []
        for i, fut in enumerate(futs):
            results.append(fut.result())
            if progress is not None:
                progress(i + 1, freqs.size, float(freqs[i]), results[-1])
    finally:
        if own:
            ex.shutdown()
    rows = tuple({"mesh_frequency_hz": float(f), **r.summary()} for f, r in zip(freqs, results))
    return SweepResult(freqs, direction, tuple(results), rows)


HISTORY_KEYS = ("dte_m", "mesh_force_n", "fbx1_n", "fby1_n", "fbx2_n", "fby2_n")
PAIR_KEYS = ("tooth_force_n", "sliding_friction_n", "rolling_friction_n", "mesh_damping_ns_per_m", "f1_n", "f2_n")


def write_npz(sweep: SweepResult, path) -> None:
    """Compact binary of the time histories over a mesh cycle of every point (point-major)."""
    arrays = {"mesh_frequency_hz": sweep.frequencies_hz, "direction": np.array(sweep.direction)}
    res = [r for r in sweep.results if not isinstance(r, FailedPoint)]
    arrays["mesh_frequency_hz"] = np.array([r.config.operating.mesh_frequency_hz for r in res])
    dyn = [getattr(r, "dynamics", r) for r in res]
    arrays["cycle_position"] = np.asarray(dyn[0].cycle_position)
    for k in HISTORY_KEYS:
        arrays[k] = np.stack([np.asarray(getattr(d, k)) for d in dyn])
    if all(hasattr(r, "pairs") for r in res):
        for k in PAIR_KEYS:
            arrays["pair_" + k] = np.stack([np.asarray(getattr(r.pairs, k)) for r in res])
    ok = [not isinstance(r, FailedPoint) for r in sweep.results]
    for k in ("dte_rms_m", "fby_rms_n", "fbx_rms_n", "contact_loss", "residual", "converged", "iterations"):
        arrays[k] = sweep.column(k)[ok]
    np.savez_compressed(path, **arrays)
