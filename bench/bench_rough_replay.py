"""The rough step kernel's switches compared on the same calls: every TRIBODYN_BENCH_EVERY-th call
(default 5) of distributive.fb_newton_krylov in the 3000 Hz, Rq 0.66 um engagement (the first feedback
of the coupled point, as bench rough_engagement) is recorded, then replayed through the kernel once a
variant, the variants interleaved call by call, TRIBODYN_BENCH_REPEAT times (default 5; the minimum
counts). Not a test: prints figures and ratios.

    python -m bench rough_replay
    TRIBODYN_BENCH_EVERY=10 TRIBODYN_BENCH_REPEAT=3 python -m bench rough_replay
    TRIBODYN_BENCH_AGAINST=397d024 python -m bench rough_replay    # also another commit's kernel

This machine's speed drifts by up to 2x within minutes, so whole-engagement runs
(bench rough_engagement) cannot resolve a few percent; replaying the same kernel calls interleaved
can. Variants: the configured kernel; the preconditioner built every Newton step
(tuning.distributive_reuse_preconditioner off); without the contraction test
(tuning.distributive_error_estimate off). Printed a variant: ms a call, the ratio to the configured
kernel, Newton and GMRES iterations and preconditioner factorisations a call, calls not converged,
and the largest distance of its roots from the configured kernel's in p_H. TRIBODYN_BENCH_AGAINST=<rev>
adds the step kernel of another commit (its core/ from `git archive`, imported as a package of its
own, given the arguments its signature names) as one more variant: two commits compared on the same
calls in one process."""
from __future__ import annotations

import importlib
import inspect
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from tribodyn.core.threads import one_blas_thread

one_blas_thread()

import numpy as np  # noqa: E402

from tribodyn.core import ehl  # noqa: E402
from tribodyn.core.config import Roughness, load_config  # noqa: E402
from tribodyn.core.ehl import distributive as ehl_distributive  # noqa: E402
from tribodyn.core.ehl.distributive_krylov import workspace  # noqa: E402

FREQUENCY_HZ, RQ_UM = 3000.0, 0.66
VARIANTS = (("configured", {}),
            ("preconditioner built every Newton step", {"reuse_below": 0.0}),
            ("without the contraction test", {"error_estimate": False}))


def record(every: int) -> list:
    """The arguments of every `every`-th step kernel call of the engagement (arrays copied)."""
    cfg = load_config(None, {"operating.mesh_frequency_hz": FREQUENCY_HZ})
    kernel, calls, count = ehl_distributive.fb_newton_krylov, [], [0]

    def spy(*args):
        count[0] += 1
        if count[0] % every == 0:
            calls.append([a.copy() if isinstance(a, np.ndarray) else a for a in args])
        return kernel(*args)

    def progress(k, n):
        if k % max(1, n // 5) == 0:
            print(f"  recording: step {k}/{n}", flush=True)

    ehl_distributive.fb_newton_krylov = spy
    try:
        ehl.solve_engagement(ehl.example_kinematics(FREQUENCY_HZ), cfg.lubricant_state(),
                             Roughness.from_rq(RQ_UM * 1e-6), cfg.gear, cfg.ehl, progress=progress)
    finally:
        ehl_distributive.fb_newton_krylov = kernel
    print(f"  {len(calls)} of {count[0]} kernel calls recorded")
    return calls


def kernel_of(rev: str, where: Path):
    """distributive.fb_newton_krylov of commit rev: its core/ unpacked under `where` as the package
    tribodyn_<rev>.core (core/ imports only relatively, so it runs beside this one)."""
    root = Path(__file__).resolve().parent.parent
    blob = subprocess.run(["git", "-C", str(root), "archive", rev, "core"], check=True, capture_output=True).stdout
    pkg = where / f"tribodyn_{rev}"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(pkg, filter="data")
    sys.path.insert(0, str(where))
    # its core configures numba's cache for its own sources on import (core/kernel_cache.py): keep
    # that for its kernels, and give this core's kernels their own directory back afterwards
    import numba
    saved = {k: os.environ.get(k) for k in ("NUMBA_CACHE_DIR", "TRIBODYN_NUMBA_CACHE_BASE")}, numba.config.CACHE_DIR
    try:
        return importlib.import_module(f"tribodyn_{rev}.core.ehl.distributive").fb_newton_krylov
    finally:
        for k, v in saved[0].items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        numba.config.CACHE_DIR = saved[1]


def main():
    every = int(os.environ.get("TRIBODYN_BENCH_EVERY", "5"))
    repeat = int(os.environ.get("TRIBODYN_BENCH_REPEAT", "5"))
    against = os.environ.get("TRIBODYN_BENCH_AGAINST", "")
    kernel = ehl_distributive.fb_newton_krylov
    names = list(inspect.signature(kernel.py_func).parameters)
    at = {name: names.index(name) for name in ("reuse_below", "error_estimate", "work", "p_scale", "band_q")}
    variants = [(name, kernel, change) for name, change in VARIANTS]
    tmp = tempfile.TemporaryDirectory()
    if against:
        variants.append((f"the kernel of {against}", kernel_of(against, Path(tmp.name)), {}))
    calls = record(every)
    n = calls[0][0].shape[0]
    work = workspace(n, ehl_distributive.GMRES_MAX, calls[0][at["band_q"]])

    # each variant's kernel arguments as indices into a recorded call (another commit's kernel takes
    # those its signature names; a newer argument is absent there)
    picks = [[names.index(q) for q in inspect.signature(fn.py_func).parameters if q in names] for _, fn, _ in variants]

    def arguments(args, v):
        """A fresh copy of the recorded call for variant v (the kernel writes into some arrays)."""
        a = [x.copy() if isinstance(x, np.ndarray) else x for x in args]
        a[at["work"]] = work                   # one workspace: as the solver's, allocated once
        for name, value in variants[v][2].items():
            a[at[name]] = value
        return [a[i] for i in picks[v]]

    for v, (_, fn, _) in enumerate(variants):    # compiled and warm before timing
        fn(*arguments(calls[0], v))
    nv = len(variants)
    best = np.full((nv, len(calls)), np.inf)
    out = [[None] * len(calls) for _ in variants]
    for r in range(repeat):
        for c, args in enumerate(calls):
            order = range(nv) if (r + c) % 2 == 0 else reversed(range(nv))
            for v in order:
                a = arguments(args, v)
                t = time.perf_counter()
                o = variants[v][1](*a)
                best[v, c] = min(best[v, c], time.perf_counter() - t)
                out[v][c] = o
        print(f"  replay {r + 1}/{repeat}", flush=True)
    p_scale = calls[0][at["p_scale"]]
    print(f"rough step kernel, {FREQUENCY_HZ:g} Hz, Rq {RQ_UM:g} um, N {n}: {len(calls)} recorded calls, min of {repeat}")
    for v, (name, _, _) in enumerate(variants):
        o = out[v]
        dist = max(float(np.abs(a[1] - b[1]).max()) / p_scale for a, b in zip(o, out[0]))
        # factorisations: the eleventh output (kernels before it factored once a Newton iteration)
        factors = np.mean([x[10] if len(x) > 10 else x[4] for x in o])
        print(f"  {name}: {best[v].mean() * 1e3:.3f} ms a call ({best[0].sum() / best[v].sum():.3f}x the configured "
              f"kernel's speed); Newton {np.mean([x[4] for x in o]):.3f}, GMRES {np.mean([x[8] for x in o]):.1f}, "
              f"factorisations {factors:.2f} a call; {sum(not x[0] for x in o)} not converged; "
              f"roots within {dist:.1e} p_H of the configured kernel's")
    tmp.cleanup()


if __name__ == "__main__":
    main()
