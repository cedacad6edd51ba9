"""Benchmark of the transient mixed EHL solver (issue 4). Not a test: prints figures.

    .venv/bin/python bench/bench_ehl.py [--grid 1024] [--rough-steps 60] [--full-rough] [--skip-convergence]

1. one DC-FFT deflection evaluation at the grid (the unit of cost);
2. one full smooth engagement of the paper's pair at 3000 Hz, 90 C (time steps, seconds, s/step,
   ratio to one deflection), cm and Fs along the path;
3. the rough engagement (Rq 0.66 um, 90 C, dx <= 1 um): by default a window of --rough-steps time
   steps around the pitch point (the full engagement, ~8000 steps, with --full-rough), per-step
   cost and the extrapolated cost of the full engagement; cm, Fs there vs smooth;
4. grid and time-step convergence (smooth engagement: N vs 2N, dt vs dt/2), relative changes of
   h_min, Fs and cm;
5. where the time goes (cProfile of the rough window; not with --full-rough, whose per-step figure
   would carry the profiler's overhead).
"""
from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import time

from tribodyn.core.threads import one_blas_thread

one_blas_thread()     # the figures are for one core: before numpy loads BLAS

import numpy as np  # noqa: E402

from tribodyn.core import ehl, hertz  # noqa: E402
from tribodyn.core.config import Config, EHLOptions, Roughness  # noqa: E402


def deflection_cost(n: int, repeat: int = 2000) -> float:
    grid = ehl.Grid(1.85e-4, n, hertz.effective_modulus(207e9, 0.3))
    p = np.random.default_rng(0).random(n)
    grid.deflect(p)
    t0 = time.perf_counter()
    for _ in range(repeat):
        grid.deflect(p)
    return (time.perf_counter() - t0) / repeat


def summary(name, res, t_fft):
    n = res.time_s.shape[0]
    per = res.elapsed_s / n
    cm = res.mesh_damping_ns_per_m
    k = int(np.argmax(cm))
    print(f"{name}: N = {res.grid_points}, dx = {res.dx_m * 1e6:.3f} um, dt = {res.dt_s * 1e9:.2f} ns, "
          f"steps = {n}, {res.elapsed_s:.2f} s, {per * 1e3:.2f} ms/step = {per / t_fft:.0f} deflection "
          f"evaluations/step, Newton iterations/step {res.newton_iterations.mean():.1f}, "
          f"LU factorisations {res.factorizations}, split steps {int(np.count_nonzero(res.step_splits))}")
    print(f"    cm max {cm.max():.4g} N s/m at s = {res.engagement_position[k]:.3f}; cm mean {cm.mean():.4g}; "
          f"|Fs| max {np.abs(res.sliding_friction_n).max():.4g} N; |Fr| max {np.abs(res.rolling_friction_n).max():.4g} N; "
          f"h_min min {np.nanmin(res.h_min_m):.3e} m; asperity load fraction mean "
          f"{res.asperity_load_fraction.mean():.3f}; load balance max {res.load_balance_error.max():.1e}")


def table(res, every: int):
    print("      s      cm[Ns/m]   Fs[N]     Fr[N]    h_min[m]   h_c[m]    p_max[Pa]  asp.frac")
    for k in range(0, res.time_s.shape[0], every):
        print(f"    {res.engagement_position[k]:.3f}  {res.mesh_damping_ns_per_m[k]:9.4g} {res.sliding_friction_n[k]:9.4g} "
              f"{res.rolling_friction_n[k]:9.4g} {res.h_min_m[k]:10.3e} {res.h_central_m[k]:10.3e} "
              f"{res.p_max_pa[k]:10.3e} {res.asperity_load_fraction[k]:6.3f}")


def rel(a, b):
    return float(abs(a / b - 1)) if b != 0 else float("inf")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--grid", type=int, default=1024)
    ap.add_argument("--rough-steps", type=int, default=60)
    ap.add_argument("--full-rough", action="store_true")
    ap.add_argument("--skip-convergence", action="store_true")
    ap.add_argument("--frequency", type=float, default=3000.0)
    a = ap.parse_args(argv)

    cfg = Config()
    lub, gear = cfg.lubricant_state(), cfg.gear
    print(f"lubricant at 90 C: eta0 = {lub.eta0_pa_s:.4g} Pa s, alpha = {lub.alpha_per_pa:.4g} 1/Pa, "
          f"tau0 = {lub.eyring_stress_pa:.3g} Pa; contact film {ehl.CONTACT_FILM_M:g} m")
    t_fft = deflection_cost(a.grid)
    print(f"1. DC-FFT deflection at N = {a.grid}: {t_fft * 1e3:.4f} ms")

    kin = ehl.example_kinematics(a.frequency)
    smooth = ehl.solve_engagement(kin, lub, Roughness(), gear, EHLOptions(grid_points=a.grid))
    print("2. smooth engagement, 90 C, fm = %g Hz" % a.frequency)
    summary("   smooth", smooth, t_fft)
    table(smooth, max(1, smooth.time_s.shape[0] // 14))

    rough_cfg = Roughness.from_rq(0.66e-6)
    opts = EHLOptions(grid_points=a.grid, max_dx_m=1e-6)
    if a.full_rough:
        kin_r = kin
        label = "full engagement"
    else:
        # a window of about --rough-steps rule-based steps centred on the pitch point
        r1p = 0.5 * 51.303e-3
        s_pitch = (r1p - 17.88e-3) / (33.42e-3 - 17.88e-3) * 1.7547
        umax = float(max(kin.u1_m_s.max(), kin.u2_m_s.max()))
        dx = 4 * float(hertz.half_width(kin.load_n / kin.face_width_m,
                                        hertz.equivalent_radius(kin.r1_m, kin.r2_m), hertz.effective_modulus(207e9, 0.3)).max()) / (a.grid - 1)
        dx = min(dx, 1e-6)
        ds = a.rough_steps * dx * opts.rough_cells_per_step / umax * a.frequency
        kin_r = ehl.example_kinematics(a.frequency, window=(s_pitch - ds / 2, s_pitch + ds / 2), points=21)
        label = f"window s = {s_pitch - ds / 2:.4f} .. {s_pitch + ds / 2:.4f} around the pitch point"
    print(f"3. rough engagement, Rq = 0.66 um, 90 C ({label})")
    # the window runs under the profiler (section 5); the full engagement does not, so that its per-step
    # figure is the solver's (python -m bench rough_engagement gives the same with the kernel's share)
    prof = None if a.full_rough else cProfile.Profile()
    if prof is not None:
        prof.enable()
    rough = ehl.solve_engagement(kin_r, lub, rough_cfg, gear, opts)
    if prof is not None:
        prof.disable()
    summary("   rough", rough, t_fft)
    if rough.notes:
        print("    note:", "; ".join(rough.notes))
    full_steps = int(math.ceil(1.7547 / a.frequency * float(max(kin.u1_m_s.max(), kin.u2_m_s.max()))
                                / (rough.dx_m * opts.rough_cells_per_step)))     # the rough rule dt = c dx / max|u|
    print(f"    full engagement would take {full_steps} steps -> about {full_steps * rough.elapsed_s / rough.time_s.shape[0]:.0f} s "
          f"at this per-step cost")
    table(rough, max(1, rough.time_s.shape[0] // 8))
    sm_at = np.interp(rough.engagement_position, smooth.engagement_position, smooth.mesh_damping_ns_per_m)
    fs_at = np.interp(rough.engagement_position, smooth.engagement_position, smooth.sliding_friction_n)
    print(f"    same window, smooth: cm mean {sm_at.mean():.4g} N s/m, Fs mean {fs_at.mean():.4g} N; "
          f"rough: cm mean {rough.mesh_damping_ns_per_m.mean():.4g} N s/m, Fs mean {rough.sliding_friction_n.mean():.4g} N")

    if not a.skip_convergence:
        print("4. convergence (smooth engagement, 90 C): N -> 2N at the rule time step, dt -> dt/2 at N")
        base_n = a.grid // 2
        r_a = ehl.solve_engagement(kin, lub, Roughness(), gear, EHLOptions(grid_points=base_n))
        r_n = ehl.solve_engagement(kin, lub, Roughness(), gear, EHLOptions(grid_points=2 * base_n))
        steps = r_a.time_s.shape[0] - 1
        r_t = ehl.solve_engagement(kin, lub, Roughness(), gear, EHLOptions(grid_points=base_n, steps_per_engagement=2 * steps))
        inside = slice(5, -5)
        for name in ("h_min_m", "sliding_friction_n", "mesh_damping_ns_per_m"):
            va = getattr(r_a, name)
            vn = getattr(r_n, name)
            vt = np.interp(r_a.time_s, r_t.time_s, getattr(r_t, name))
            scale = np.max(np.abs(va[inside]))
            dn = np.max(np.abs(va[inside] - vn[inside])) / scale
            dtt = np.max(np.abs(va[inside] - vt[inside])) / scale
            print(f"    {name:24s} max change / max value: N {base_n}->{2 * base_n}: {dn * 100:.3f} %, "
                  f"dt -> dt/2: {dtt * 100:.3f} %")

    if prof is None:
        print("5. profile: left out with --full-rough (run the window for it)")
        return
    print("5. profile of the rough run (cumulative time, top entries):")
    s = io.StringIO()
    pstats.Stats(prof, stream=s).sort_stats("tottime").print_stats(8)
    for line in s.getvalue().splitlines()[6:20]:
        print("   ", line)


if __name__ == "__main__":
    main()
