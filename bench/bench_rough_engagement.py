"""The rough EHL time step averaged over a whole engagement: issue 25's per-step targets (<= 4 ms and
<= 4 Newton iterations a step at N 1024). Not a test: prints figures and ratios, draws a plot.

    python -m bench rough_engagement
    TRIBODYN_BENCH_FREQUENCY=1700 TRIBODYN_BENCH_RQ=0.3 TRIBODYN_BENCH_SET=ehl.max_dx_m=5e-7 python -m bench rough_engagement
    TRIBODYN_BENCH_SET=ehl.contact_open_width=2,ehl.max_dx_m=5e-7 python -m bench rough_engagement

One engagement of the paper's pair on its quasi-static kinematics (ehl.example_kinematics, the first
feedback of a coupled point), rough surfaces of Rq TRIBODYN_BENCH_RQ [um] (default 0.66), the
config's EHL options with any TRIBODYN_BENCH_SET overrides, one thread, no profiler. Printed: steps,
CPU seconds, ms a step and the part inside the step kernel (distributive.fb_newton_krylov), Newton and
GMRES iterations a step, the ratios to the targets, the outputs' rms and extremes (Fs, cm, asperity load
fraction, h_min), and the iterations and times along the engagement in 14 bins of s.
The machine's speed drifts by up to 2x within minutes on shared hosts, so the step is also printed in
deflections: one K p by FFT at the engagement's N (the step kernel's, called from compiled code), timed
before and after the run (min of batches). A rough guide only: the FFT and the rest of the step do not
slow down alike (the same code measured 312-435 deflections a step within one hour); only interleaved
replays of the same kernel calls compare code reliably. The issue's goal of 1 ms was put as about 26
deflections.
Short windows started from a steady state (bench ehl_distributive) take fewer Newton iterations than
the developed transient film of a whole engagement; this is the figure the target is about.
Writes docs/results/rough_engagement_<f>hz_rq<rq>[_<override>...].png (Newton iterations and ms a step
along s; overrides named as bench rough_point names them)."""
from __future__ import annotations

import os
import time
from pathlib import Path

from tribodyn.core.threads import one_blas_thread

one_blas_thread()

import numba as nb  # noqa: E402
import numpy as np  # noqa: E402

from tribodyn.core import ehl  # noqa: E402
from tribodyn.core.config import Roughness, load_config, parse_override  # noqa: E402
from tribodyn.core.ehl import distributive as ehl_distributive  # noqa: E402
from tribodyn.core.ehl.distributive_krylov import deflect  # noqa: E402
from tribodyn.core.ehl.grid import Grid  # noqa: E402

from bench.bench_ehl_distributive import _Counter  # noqa: E402  (the kernel's CPU and iterations)

OUT = Path(__file__).resolve().parent.parent / "docs" / "results"
TARGET_MS, TARGET_NEWTON = 4.0, 4.0      # issue 25, N 1024
BINS = 14


def solve(f_hz: float, rq_um: float, overrides: dict):
    """(result, CPU s a step (array), kernel CPU s a step (array), GMRES iterations in all)."""
    cfg = load_config(None, {"operating.mesh_frequency_hz": f_hz, **overrides})
    kin = ehl.example_kinematics(f_hz)
    clock = _Counter()               # counts the kernel's CPU once its stamps start (the first step left out)
    stamps, kstamps = clock.stamps, []

    def progress(k, n):
        stamps.append(time.process_time())
        kstamps.append(clock.cpu)
        if k % max(1, n // 10) == 0:
            print(f"  step {k}/{n}", flush=True)

    ehl_distributive.fb_newton_krylov = clock
    try:
        t0 = time.process_time()
        res = ehl.solve_engagement(kin, cfg.lubricant_state(), Roughness.from_rq(rq_um * 1e-6), cfg.gear, cfg.ehl,
                                   progress=progress)
    finally:
        ehl_distributive.fb_newton_krylov = clock.kernel
    per = np.diff(np.concatenate([[t0], stamps]))
    kper = np.diff(np.concatenate([[0.0], kstamps]))
    return res, per, kper, clock.gmres


@nb.njit(cache=True)
def _deflections(p, kf, nfft, out, calls):
    for _ in range(calls):
        deflect(p, kf, nfft, out)


def deflection_us(n: int, batches: int = 7, calls: int = 300) -> float:
    """The machine's speed now: us for one deflection K p at N n (the step kernel's FFT, called from
    compiled code as the kernel calls it), min of `batches` batches."""
    g = Grid(1e-4, n, 2.3e11)
    p, out = np.random.default_rng(0).random(n), np.empty(n)
    _deflections(p, g.kf, g.nfft, out, 1)
    best = np.inf
    for _ in range(batches):
        t = time.perf_counter()
        _deflections(p, g.kf, g.nfft, out, calls)
        best = min(best, (time.perf_counter() - t) / calls)
    return best * 1e6


def plot(res, per_ms, path: Path, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s = res.engagement_position[1:]
    its = np.asarray(res.newton_iterations)[1:]
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    edges = np.linspace(s.min(), s.max(), BINS + 1)
    mid = 0.5 * (edges[1:] + edges[:-1])
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, BINS - 1)
    for a, y, lab, tgt in ((ax[0], its, "Newton iterations a step", TARGET_NEWTON), (ax[1], per_ms, "ms a step (CPU)", TARGET_MS)):
        a.plot(s, y, ".", ms=1.5, alpha=0.3, color="0.4", label="each step")
        a.plot(mid, [y[idx == b].mean() if np.any(idx == b) else np.nan for b in range(BINS)], "o-", label="bin mean")
        a.axhline(tgt, color="r", ls="--", lw=1, label="target")
        a.set_ylabel(lab)
        a.set_ylim(0, np.percentile(y, 99.5) * 1.1)
        a.grid(alpha=0.3)
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].set_xlabel("engagement position s [mesh periods]")
    ax[0].set_title(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    f_hz = float(os.environ.get("TRIBODYN_BENCH_FREQUENCY", "3000"))
    rq_um = float(os.environ.get("TRIBODYN_BENCH_RQ", "0.66"))
    sets = [kv for kv in os.environ.get("TRIBODYN_BENCH_SET", "").split(",") if kv]
    overrides = dict(parse_override(kv) for kv in sets)
    n_grid = load_config(None, overrides).ehl.grid_points
    ref_before = deflection_us(n_grid)
    res, per, kper, gmres = solve(f_hz, rq_um, overrides)
    ref_after = deflection_us(res.grid_points)
    its = np.asarray(res.newton_iterations)
    n = its.shape[0] - 1             # the steps after the first (the first holds the steady start and ramp)
    cpu, kcpu = float(per[1:].sum()), float(kper[1:].sum())
    ms, kms, nit = cpu / n * 1e3, kcpu / n * 1e3, float(its[1:].mean())
    print(f"rough engagement {f_hz:g} Hz, Rq {rq_um:g} um, N {res.grid_points}, dx {res.dx_m * 1e6:.3f} um"
          f"{' (' + ', '.join(sets) + ')' if sets else ''}: {n} steps after the first, {cpu:.1f} s CPU "
          f"(first step {per[0]:.1f} s)")
    print(f"  {ms:.2f} ms a step ({kms:.2f} in the step kernel, {ms - kms:.2f} around it): {ms / TARGET_MS:.2f}x the "
          f"target {TARGET_MS:g} ms")
    print(f"  {nit:.2f} Newton iterations a step: {nit / TARGET_NEWTON:.2f}x the target {TARGET_NEWTON:g}; "
          f"{gmres / max(its.sum(), 1):.1f} GMRES iterations a Newton iteration; "
          f"{1e3 * kcpu / max(its[1:].sum(), 1):.3f} ms of kernel a Newton iteration")
    ref = 0.5 * (ref_before + ref_after)
    print(f"  machine speed: a deflection at N {res.grid_points} took {ref_before:.1f} us before the run, "
          f"{ref_after:.1f} after; a step costs {ms * 1e3 / ref:.0f} deflections ({kms * 1e3 / ref:.0f} in the "
          f"kernel): {TARGET_MS:g} ms a step where a deflection takes {TARGET_MS * 1e3 / (ms * 1e3 / ref):.1f} us "
          f"(if the whole step speeds up with it)")
    # the outputs, for comparing discretisations (grid, time step, contact open width) at a glance
    on = res.in_contact
    fs, cm, asp = res.sliding_friction_n[on], res.mesh_damping_ns_per_m[on], res.asperity_load_fraction[on]
    rms = lambda v: float(np.sqrt(np.mean(v * v)))  # noqa: E731
    print(f"  Fs rms {rms(fs):.4g} N, max |Fs| {np.abs(fs).max():.4g} N; cm rms {rms(cm):.4g} N s/m; asperity load "
          f"fraction mean {asp.mean():.3g}, max {asp.max():.3g}; h_min mean {np.nanmean(res.h_min_m[on]) * 1e9:.3g} nm")
    if res.notes:
        print("  notes:", "; ".join(res.notes))
    s = res.engagement_position[1:]
    edges = np.linspace(s.min(), s.max(), BINS + 1)
    idx = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, BINS - 1)
    print("      s range      steps  Newton/step  ms/step")
    for b in range(BINS):
        m = idx == b
        if m.any():
            print(f"    {edges[b]:.3f}-{edges[b + 1]:.3f}  {m.sum():5d}  {its[1:][m].mean():10.2f}  {per[1:][m].mean() * 1e3:7.2f}")
    # named as bench rough_point names its files (ehl.max_dx_m=5e-7: _dx0.5)
    tags = [f"dx{float(v) * 1e6:g}" if k == "ehl.max_dx_m" else f"{k.split('.')[-1]}{v}" for k, v in overrides.items()]
    path = OUT / ("_".join([f"rough_engagement_{f_hz:g}hz_rq{rq_um:g}", *tags]) + ".png")
    plot(res, per[1:] * 1e3, path, f"rough engagement {f_hz:g} Hz, Rq {rq_um:g} um, N {res.grid_points}: "
                                   f"{nit:.2f} Newton iterations, {ms:.2f} ms a step")
    print(f"  plot: {path}")


if __name__ == "__main__":
    main()
