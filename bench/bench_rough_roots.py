"""Two roots of one rough time step: how far a rough engagement's result depends on which one Newton
reaches (docs/ehl.md, "Non-unique roots at asperity pockets").

    python -m bench rough_roots            # 2500 Hz, Rq 0.66 um, the paper's resolution (about 2 min)
    TRIBODYN_BENCH_FREQUENCY=1700 python -m bench rough_roots
    TRIBODYN_BENCH_SET=ehl.max_dx_m=5e-7 python -m bench rough_roots    # a finer grid

The point's first Eq. 12 feedback as a sweep solves it: the uncoupled dynamics from the uncoupled
continuation up from 500 Hz, then one rough engagement on its kinematics, solved twice with the Newton
tolerance 0.99e-7 and 1.01e-7 p_H (the roots move by about 1e-8 p_H), then the dynamics with each
engagement's lubrication. Prints the steps whose states differ by more than 1e-5 of the peak
pressure, their friction, and DTE, Fby, Fbx rms and cm max from each. Writes
docs/results/rough_roots_<f>hz[_rq<um>][_dx<um>].png (Fs along the engagement and the difference between the two, and
the pressure at the step that differs most).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from tribodyn.core.config import Roughness, load_config, parse_override
from tribodyn.core.coupling import dynamics_step
from tribodyn.core.ehl import EHLTuning, solve_engagement
from tribodyn.core.sweep import restart_state, run_sweep, uncoupled_point
from tribodyn.core.threads import one_blas_thread

SLOW = True
OUT = Path(__file__).resolve().parent.parent / "docs" / "results"
TOLERANCES = (0.99e-7, 1.01e-7)


def main(argv=None):
    one_blas_thread()
    f_hz = float(os.environ.get("TRIBODYN_BENCH_FREQUENCY", "2500"))
    rq_um = float(os.environ.get("TRIBODYN_BENCH_RQ", "0.66"))
    extra = dict(parse_override(kv) for kv in os.environ.get("TRIBODYN_BENCH_SET", "").split(",") if kv)
    cfg = load_config(None, {"operating.mesh_frequency_hz": f_hz, **extra}).replace(roughness=Roughness.from_rq(rq_um * 1e-6))
    freqs = [float(f) for f in np.arange(500.0, f_hz, 100.0)] + [f_hz]
    seed = restart_state(run_sweep(cfg, freqs, uncoupled_point).results[-1])
    dyn, kin = dynamics_step(cfg, None, initial_state=seed)
    engs, dyns = [], []
    disc = None
    for tol in TOLERANCES:
        eng = solve_engagement(kin, cfg.lubricant_state(), cfg.roughness, cfg.gear, cfg.ehl, keep_states=True,
                               tuning=EHLTuning(tol_dp=tol), discretization=disc)
        disc = eng.discretization
        engs.append(eng)
        dyns.append(dynamics_step(cfg, eng.to_lubrication(kin.engagement_position), initial_state=seed)[0])
        print(f"tol_dp {tol:.3g}: N {eng.grid_points}, {len(eng.time_s)} steps; notes: {list(eng.notes)}", flush=True)
    a, b = engs
    on = a.in_contact & b.in_contact
    pmax = float(np.max(a.p_max_pa))
    dp = np.zeros(len(a.time_s))
    dp[on] = np.abs(a.states.p_pa[on].astype(float) - b.states.p_pa[on].astype(float)).max(axis=1) / pmax
    apart = np.nonzero(dp > 1e-5)[0]
    print(f"steps whose states differ by more than 1e-5 of p_max: {apart.size} of {int(on.sum())}"
          + (f" (first {apart[0]}; max {dp.max():.3g} at step {int(np.argmax(dp))}); before the first: "
             f"{dp[:apart[0]].max():.2g}" if apart.size else ""))
    for k in apart[:5]:
        print(f"  step {k}: max|dp| / p_max {dp[k]:.3g}, Fs {a.sliding_friction_n[k]:.4g} against {b.sliding_friction_n[k]:.4g} N")
    for tol, d, e in zip(TOLERANCES, dyns, engs):
        s = d.summary()
        print(f"tol_dp {tol:.3g}: DTE rms {s['dte_rms_m'] * 1e6:.6f} um, Fby rms {s['fby_rms_n']:.4f} N, "
              f"Fbx rms {s['fbx_rms_n']:.5f} N, cm max {np.max(e.mesh_damping_ns_per_m):.4f} N s/m", flush=True)
    sa, sb = dyns[0].summary(), dyns[1].summary()
    print(f"relative differences: DTE {abs(sa['dte_rms_m'] / sb['dte_rms_m'] - 1):.2g}, Fby "
          f"{abs(sa['fby_rms_n'] / sb['fby_rms_n'] - 1):.2g}, Fbx {abs(sa['fbx_rms_n'] / sb['fbx_rms_n'] - 1):.2g}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    k = int(np.argmax(dp))
    fig, ax = plt.subplots(2, 1, figsize=(9, 6.5))
    ax[0].plot(a.engagement_position, a.sliding_friction_n, lw=0.6, color="0.6", label=f"Fs (tol_dp {TOLERANCES[0]:.3g} p_H)")
    ax[0].plot(a.engagement_position, a.sliding_friction_n - b.sliding_friction_n, lw=1.0, color="C3",
               label=f"Fs({TOLERANCES[0]:.3g}) - Fs({TOLERANCES[1]:.3g})")
    ax[0].set_xlabel("engagement position s")
    ax[0].set_ylabel("Fs [N]")
    ax[0].legend()
    ax[0].set_title(f"{f_hz:.0f} Hz, Rq {rq_um} um: Fs along the engagement and its difference between the two tolerances")
    x = a.x_m * 1e6
    lo, hi = max(0, int(np.argmax(np.abs(a.states.p_pa[k] - b.states.p_pa[k]))) - 30), None
    hi = min(len(x), lo + 60)
    for e, tol, ls in zip(engs, TOLERANCES, ("-o", "--x")):
        ax[1].plot(x[lo:hi], e.states.p_pa[k][lo:hi] / 1e9, ls, ms=3, lw=0.8, label=f"tol_dp {tol:.3g} p_H")
    ax[1].set_xlabel("x [um]")
    ax[1].set_ylabel("p [GPa]")
    ax[1].set_title(f"pressure at step {k}, where the two roots differ most")
    ax[1].legend()
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    tag = "".join(f"_dx{v * 1e6:g}" if k == "ehl.max_dx_m" else f"_{k.split('.')[-1]}{v}" for k, v in extra.items())
    rq_tag = "" if rq_um == 0.66 else f"_rq{rq_um:g}"     # the default roughness keeps the short name
    path = OUT / f"rough_roots_{f_hz:.0f}hz{rq_tag}{tag}.png"
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
