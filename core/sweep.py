"""Generic mesh-frequency sweep with continuation (DESIGN §2-3).

Points are solved in the order given (up: ascending, down: descending); each point starts from
its neighbour's periodic state, so a sweep stays on a branch until it ends and jumps where the
physics jumps (hysteresis between up and down sweeps). The point solver is any callable
`point_solver(cfg, initial_state) -> result`, where result has `.summary() -> dict` and carries the
restart data as `.initial_state` (or `.dynamics.initial_state`, as the coupled result does), so
the coupled solver reuses this module unchanged.

With an `executor` (any concurrent.futures.Executor) the points are independent instead (no
continuation; each starts from the solver's default), solved concurrently; the solver must then
be picklable (a module-level function) for process pools.
"""
from __future__ import annotations

import csv
import math
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .config import Config
from .errors import InputError, check_choice, check_range
from .progress import format_duration, time_left


def sweep_frequencies(f_from: float, f_to: float, step: float, direction: str = "up") -> np.ndarray:
    """Mesh frequencies from..to (inclusive within step/1e6) in the sweep order."""
    a = check_range("--from", f_from, 1.0, 1e5, unit="Hz")
    b = check_range("--to", f_to, 1.0, 1e5, unit="Hz")
    st = check_range("--step", step, 0.0, 1e5, lo_open=True, unit="Hz")
    check_choice("--direction", direction, ("up", "down"))
    lo, hi = min(a, b), max(a, b)
    n = int(math.floor((hi - lo) / st + 1e-6)) + 1
    if n > 100000:
        raise InputError("--step", step, f">= {(hi - lo) / 100000:g} Hz", "more than 100000 points")
    f = lo + st * np.arange(n)
    return f if direction == "up" else f[::-1].copy()


def with_frequency(cfg: Config, mesh_frequency_hz: float) -> Config:
    return cfg.replace(operating=replace(cfg.operating, mesh_frequency_hz=float(mesh_frequency_hz)))


def uncoupled_point(cfg: Config, initial_state=None):
    """The default point solver: dynamics alone (Fs = Fr = cm = 0)."""
    from .dynamics import solve_periodic
    return solve_periodic(cfg, None, initial_state=initial_state)


def restart_state(result):
    st = getattr(result, "initial_state", None)
    if st is None and hasattr(result, "dynamics"):
        st = getattr(result.dynamics, "initial_state", None)
    return st


@dataclass(frozen=True)
class SweepResult:
    frequencies_hz: np.ndarray      # in the order solved
    direction: str                  # "up", "down" or "independent"
    results: tuple                  # point results, same order
    rows: tuple                     # dicts: mesh_frequency_hz + result.summary()

    def column(self, key: str) -> np.ndarray:
        return np.array([r.get(key, np.nan) for r in self.rows], dtype=float)

    def to_csv(self, path) -> Path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        keys: list[str] = []
        for r in self.rows:
            for k, v in r.items():
                if k not in keys and not isinstance(v, (list, tuple, dict)):
                    keys.append(k)
        with p.open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys, extrasaction="ignore")
            w.writeheader()
            for r in self.rows:
                w.writerow({k: r.get(k, "") for k in keys})
        return p


def run_sweep(cfg: Config, frequencies, point_solver: Callable = uncoupled_point, *, direction: str | None = None,
              progress: Callable | None = None, executor: Executor | None = None,
              initial_state=None) -> SweepResult:
    """Solve point_solver at each mesh frequency in order (continuation), or concurrently on
    `executor` (independent points). progress(i, n, f_hz, result) is called after each point."""
    freqs = np.asarray(frequencies, dtype=float).ravel()
    if freqs.size == 0:
        raise InputError("frequencies", "[]", "at least one mesh frequency")
    cfgs = [with_frequency(cfg, f) for f in freqs]   # validates every frequency first
    results = []
    if executor is None:
        state = initial_state
        for i, (f, c) in enumerate(zip(freqs, cfgs)):
            res = point_solver(c, state)
            state = restart_state(res)
            results.append(res)
            if progress is not None:
                progress(i + 1, freqs.size, float(f), res)
        if direction is None:
            direction = "up" if freqs.size < 2 or freqs[-1] >= freqs[0] else "down"
    else:
        futs = [executor.submit(point_solver, c, None) for c in cfgs]
        for i, fut in enumerate(futs):
            results.append(fut.result())
            if progress is not None:
                progress(i + 1, freqs.size, float(freqs[i]), results[-1])
        direction = "independent"
    rows = tuple({"mesh_frequency_hz": float(f), **r.summary()} for f, r in zip(freqs, results))
    return SweepResult(freqs, direction, tuple(results), rows)


def progress_bar(stream, width: int = 30, clock=None):
    """A progress callback drawing `[####    ] i/n fm = F Hz, elapsed E, ETA T` on stream (stderr).
    The ETA is the mean time of the points solved so far times the points left; points read back
    from a cache (result.cached) count as done but not in that mean. A terminal gets the bar redrawn
    in place; a log (not a tty) one line a point."""
    import time
    clock = clock or time.monotonic
    t0 = clock()
    state = {"cached": 0}
    tty = getattr(stream, "isatty", lambda: False)()

    def cb(i, n, f, res):
        if getattr(res, "cached", False):
            state["cached"] += 1
        elapsed = clock() - t0
        solved = i - state["cached"]
        if i == n:
            eta = "done"
        elif solved > 0:
            eta = "ETA " + format_duration(time_left(elapsed, solved, solved + n - i))
        else:
            eta = "ETA -"
        k = int(round(width * i / n))
        s = res.summary() if hasattr(res, "summary") else {}
        flag = "" if s.get("converged", True) else " (not converged)"
        cached = f", {state['cached']} cached" if state["cached"] else ""
        line = (f"[{'#' * k}{' ' * (width - k)}] {i}/{n} fm = {f:g} Hz{flag}{cached}, "
                f"elapsed {format_duration(elapsed)}, {eta}")
        stream.write(("\r" + line + "   " + ("\n" if i == n else "")) if tty else line + "\n")
        stream.flush()
    return cb
