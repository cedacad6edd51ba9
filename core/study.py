"""Coupled sweeps over mesh frequency on any concurrent.futures.Executor.

The up/down continuation runs first, sequentially, on the cheap uncoupled dynamics
(`core.sweep.run_sweep`): each point's periodic state seeds the next, so jumps and hysteresis
follow the sweep direction. The coupled points then run independently from those seeds on
whatever executor is given (a process pool by default; a Dask `distributed` cluster through
`dask_executor`). The numbers therefore do not depend on the executor, the number of workers or
the order in which points finish.
"""
from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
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


PARENT_POLL_S = 1.0     # how often a pool worker checks that the process that started it is alive


def _exit_with_parent(parent_pid: int) -> None:
    """Pool worker initializer: a daemon thread ends the worker once its parent is gone. A killed
    report or sweep (SIGTERM, SIGKILL) otherwise leaves its workers solving their points for minutes.
    The EHL kernels release the GIL, so the thread runs during a time step."""
    def watch():
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(1)
    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def default_executor(max_workers: int | None = None) -> Executor:
    """A process pool whose workers use one BLAS thread each (unless the user set these variables):
    the points already run in parallel, and multithreaded OpenBLAS in 2 workers on 2 cores made two
    rough feedbacks 40x slower (measured: 100 s instead of 2.4 s). Spawned, not forked, because
    OpenBLAS reads the variables when it loads; the workers inherit them from this process. Each
    worker exits within PARENT_POLL_S of its parent's death."""
    one_blas_thread()
    return ProcessPoolExecutor(max_workers=max_workers or os.cpu_count() or 1,
                               mp_context=multiprocessing.get_context("spawn"),
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


# Dask re-runs a point whose worker died on another worker by itself (up to the scheduler's
# `distributed.scheduler.allowed-failures`, 3 by default, then KilledWorker); `retries` re-runs a point
# that raised. The points are pure functions of their inputs, so a re-run gives the same numbers.
DASK_RETRIES = 2


def dask_executor(address: str, retries: int = DASK_RETRIES) -> Executor:
    """A concurrent.futures Executor on a Dask cluster (optional extra `tribodyn[cluster]`); each point
    is submitted with Dask's own `retries`."""
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler", address, "an address, with the optional extra tribodyn[cluster] installed",
                         "distributed is not installed") from None
    try:
        client = Client(address, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", address, "a reachable Dask scheduler address", str(exc)) from None
    return client.get_executor(retries=retries)


@dataclass(frozen=True)
class CachedPoint:
    """A sweep point read back from a PointCache: its summary row only (what sweeps report)."""
    row: dict
    cached: bool = True

    def summary(self) -> dict:
        return dict(self.row)


class PointCache:
    """Finished points as one JSON file each under `directory`, keyed by everything the point's numbers
    depend on (the full configuration and, for a sweep point, the sweep's frequencies, which set its
    continuation seed). A killed sweep or report resumes from the points it finished. The key does not
    cover tribodyn's own code: delete the directory after changing the solver."""

    def __init__(self, directory):
        self.directory = Path(directory)

    @staticmethod
    def key(cfg: Config, context=()) -> str:
        blob = json.dumps({"config": cfg.to_dict(), "context": list(context)}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:32]

    def get(self, key: str) -> dict | None:
        p = self.directory / f"{key}.json"
        try:
            return json.loads(p.read_text())
        except (OSError, ValueError):     # missing, or cut short by a kill: solve again
            return None

    def put(self, key: str, value: dict) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        p = self.directory / f"{key}.json"
        tmp = p.with_suffix(".tmp")
        tmp.write_text(json.dumps(value))
        os.replace(tmp, p)                 # atomic: a kill leaves either the old file or the new one


def _json_row(row: dict) -> dict:
    """A summary row as plain JSON types (numpy scalars as floats; NaN stays NaN, which json reads back)."""
    return json.loads(json.dumps(row, default=float))


def coupled_sweep(cfg: Config, frequencies, executor: Executor | None = None, progress=None,
                  cache: PointCache | None = None) -> SweepResult:
    """Coupled points at `frequencies` (in sweep order), seeded by the uncoupled continuation.
    progress(i, n, f_hz, result) is called as points complete, in sweep order. A point whose
    solver fails stays in the sweep as a FailedPoint (converged False, the error text). With a
    `cache`, points found there are not solved again (CachedPoint results) and each solved point is
    stored as soon as it is collected."""
    freqs = np.asarray(frequencies, dtype=float).ravel()
    seeds = run_sweep(cfg, freqs, uncoupled_point)
    direction = seeds.direction
    cfgs = [with_frequency(cfg, f) for f in freqs]
    context = ("coupled_sweep", [float(f) for f in freqs])
    keys = [PointCache.key(c, context) for c in cfgs] if cache is not None else [None] * len(cfgs)
    found = [cache.get(k) if cache is not None else None for k in keys]
    todo = [i for i, row in enumerate(found) if row is None]
    own = executor is None and bool(todo)
    ex = executor if executor is not None else (default_executor(min(len(todo), os.cpu_count() or 1)) if todo else None)
    try:
        futs = {i: ex.submit(coupled_point, cfgs[i], restart_state(seeds.results[i]), True) for i in todo}
        results = []
        for i in range(freqs.size):
            if i in futs:
                res = futs[i].result()
                if cache is not None:
                    cache.put(keys[i], _json_row({"mesh_frequency_hz": float(freqs[i]), **res.summary()}))
            else:
                res = CachedPoint(found[i])
            results.append(res)
            if progress is not None:
                progress(i + 1, freqs.size, float(freqs[i]), res)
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
    ok = [not isinstance(r, FailedPoint) for r in sweep.results]
    res = [r for r, good in zip(sweep.results, ok) if good]
    # the frequencies of the points solved (a DynamicsResult, from --uncoupled, carries no config)
    arrays["mesh_frequency_hz"] = np.asarray(sweep.frequencies_hz, float)[ok]
    dyn = [getattr(r, "dynamics", r) for r in res]
    if dyn:
        arrays["cycle_position"] = np.asarray(dyn[0].cycle_position)
        for k in HISTORY_KEYS:
            arrays[k] = np.stack([np.asarray(getattr(d, k)) for d in dyn])
    if res and all(hasattr(r, "pairs") for r in res):
        for k in PAIR_KEYS:
            arrays["pair_" + k] = np.stack([np.asarray(getattr(r.pairs, k)) for r in res])
    for k in ("dte_rms_m", "fby_rms_n", "fbx_rms_n", "contact_loss", "residual", "converged", "iterations"):
        arrays[k] = sweep.column(k)[ok]
    np.savez_compressed(path, **arrays)
