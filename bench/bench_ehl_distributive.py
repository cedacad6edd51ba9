"""The rough EHL time step by Newton-Krylov with the distributive band preconditioner
(ehl.linear_solver "distributive", core/ehl/distributive.py) against the reused dense factorisation
("reuse", the rough default above 300 nodes before it), back to back on short rough windows along
the engagement. Not a test: prints figures.

    python -m bench ehl_distributive            # the verification set below, N = 1024
    .venv/bin/python bench/bench_ehl_distributive.py [--grid 1024] [--steps 48] [--reps 3]
        [--windows pitch_0.66_3000,0.15_0.3_1450,...] [--only distributive] [--open-width W]

A window (s, Rq, fm): the engagement around position s sized to about --steps time steps of the
rule time step on --grid nodes (dx <= 1 um). Per window and solver: ms a time step (median of --reps
runs, the time steps after the first, which also fades the roughness in), Newton iterations a step,
GMRES iterations a step and a Newton iteration, split steps; then the agreement of the two
(max |dp| / p_H over the steps, Fs, cm, Fr and the asperity load fraction relative to each step's
value, with a floor of 1e-3 of the window's peak) and the ratio of the times. One thread."""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time

from tribodyn.core.threads import one_blas_thread

one_blas_thread()

import numpy as np  # noqa: E402

from tribodyn.core import ehl, hertz  # noqa: E402
from tribodyn.core.config import Config, EHLOptions, Roughness  # noqa: E402
from tribodyn.core.ehl import distributive as ehl_distributive  # noqa: E402

S_PITCH = (0.5 * 51.303e-3 - 17.88e-3) / (33.42e-3 - 17.88e-3) * 1.7547   # the pitch point of the default pair
S_TIP = 1.68
# the verification set: positions along the engagement, both roughnesses, three mesh frequencies
WINDOWS = ("pitch_0.66_3000", "0.15_0.66_3000", "1.05_0.66_3000", "1.5_0.66_3000", "tip_0.66_3000",
           "pitch_0.3_3000", "0.15_0.3_3000", "1.5_0.3_3000", "pitch_0.66_1450", "0.15_0.66_1450",
           "pitch_0.66_2150")
OUTPUTS = ("sliding_friction_n", "mesh_damping_ns_per_m", "rolling_friction_n", "asperity_load_fraction")


def window_kinematics(s_c: float, freq: float, grid: int, steps: int, max_dx: float):
    """example_kinematics over (s_c -/+ ds / 2), ds sized to about `steps` rule time steps."""
    ep = hertz.effective_modulus(207e9, 0.3)
    ds = 0.01
    for _ in range(3):
        kin = ehl.example_kinematics(freq, window=(s_c - ds / 2, s_c + ds / 2), points=21)
        a = hertz.half_width(kin.load_n / kin.face_width_m, hertz.equivalent_radius(kin.r1_m, kin.r2_m), ep).max()
        n = max(grid, int(math.ceil(4.0 * a / max_dx)) + 1)
        dx = 4.0 * a / (n - 1)
        umax = float(max(kin.u1_m_s.max(), kin.u2_m_s.max()))
        ns = math.ceil((kin.time_s[-1] - kin.time_s[0]) * umax / (2.0 * dx))
        ds *= steps / ns
    return ehl.example_kinematics(freq, window=(s_c - ds / 2, s_c + ds / 2), points=21)


class _Counter:
    """Counts the distributive kernel's GMRES iterations and its CPU time (wraps
    distributive.fb_newton_krylov)."""

    def __init__(self):
        self.gmres = self.newton = self.fails = 0
        self.cpu = 0.0                # in the steps after the first (those the step time is taken over)
        self.stamps = []
        self.kernel = ehl_distributive.fb_newton_krylov

    def __call__(self, *args):
        t = time.process_time()
        out = self.kernel(*args)
        if self.stamps:
            self.cpu += time.process_time() - t
        self.newton += out[4]
        self.gmres += out[8]
        self.fails += out[9]
        return out


def run(kin, lub, rough, opts, reps, tuning=None):
    """(result of the first run, ms a step (median of reps), GMRES its of one run, kernel CPU ms a step
    (median of reps: the time inside the distributive kernel, without the Python step around it))."""
    per, kern = [], []
    res = gm = None
    for _ in range(reps):
        counter = _Counter()
        ehl_distributive.fb_newton_krylov = counter
        stamps = counter.stamps
        try:
            t0 = time.perf_counter()
            r = ehl.solve_engagement(kin, lub, rough, Config().gear, opts, keep_states=True, tuning=tuning,
                                     progress=lambda k, n: stamps.append(time.perf_counter()))
        finally:
            ehl_distributive.fb_newton_krylov = counter.kernel
        st = np.diff(np.concatenate([[t0], stamps]))
        per.append(st[1:].mean())
        kern.append(counter.cpu / max(len(stamps) - 1, 1))
        if res is None:
            res, gm = r, counter
    return res, float(np.median(per) * 1e3), gm, float(np.median(kern) * 1e3)


def agreement(a, b):
    on = b.in_contact
    ph = float(np.max(b.p_max_pa))
    dp = float(np.max(np.abs(a.states.p_pa[on].astype(float) - b.states.p_pa[on].astype(float)))) / ph
    dev = {}
    for name in OUTPUTS:
        x, y = getattr(a, name)[on], getattr(b, name)[on]
        # (a window without asperity contact has a zero asperity fraction throughout: 0 / 1e-300 = 0)
        dev[name] = float(np.max(np.abs(x - y) / np.maximum(np.maximum(np.abs(y), 1e-3 * np.abs(y).max()), 1e-300)))
    return dp, dev


def parse(w: str):
    s, rq, f = w.split("_")
    s_c = S_PITCH if s == "pitch" else S_TIP if s == "tip" else float(s)
    return s_c, float(rq) * 1e-6, float(f)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=48)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--max-dx", type=float, default=1e-6)
    ap.add_argument("--open-width", type=float, default=EHLOptions().contact_open_width,
                    help="ehl.contact_open_width (the default's)")
    ap.add_argument("--windows", default=",".join(WINDOWS))
    ap.add_argument("--only", default=None, help="run one solver only (e.g. distributive: no agreement, no ratio)")
    ap.add_argument("--tuning", action="append", default=[], metavar="FIELD=VALUE",
                    help="an EHLTuning field for the distributive runs (repeatable)")
    a = ap.parse_args([] if argv is None else argv)      # `python -m bench ehl_distributive`: the defaults
    lub = Config().lubricant_state()
    fields = {f.name: f.type for f in dataclasses.fields(ehl.EHLTuning)}
    over = {}
    for kv in a.tuning:
        k, v = kv.split("=")
        over[k] = (v.lower() in ("1", "true")) if "bool" in str(fields[k]) else type(getattr(ehl.EHLTuning(), k))(float(v))
    tuning = ehl.EHLTuning(**over)
    if over:
        print(f"distributive runs with tuning {over}")
    print(f"uptime: {os.popen('uptime').read().strip()}; NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")
    # compile the kernels outside the timings
    warm = ehl.example_kinematics(3000.0, window=(0.87, 0.8702), points=5)
    for ls in ("reuse", "distributive"):
        ehl.solve_engagement(warm, lub, Roughness.from_rq(0.66e-6), Config().gear,
                             EHLOptions(grid_points=a.grid, max_dx_m=a.max_dx, linear_solver=ls,
                                        contact_open_width=a.open_width))
    solvers = (a.only,) if a.only else ("reuse", "distributive")
    rows, only = [], []
    for w in a.windows.split(","):
        s_c, rq, f = parse(w)
        kin = window_kinematics(s_c, f, a.grid, a.steps, a.max_dx)
        rough = Roughness.from_rq(rq)
        out = {}
        for ls in solvers:
            opts = EHLOptions(grid_points=a.grid, max_dx_m=a.max_dx, linear_solver=ls, contact_open_width=a.open_width)
            res, ms, gm, kms = run(kin, lub, rough, opts, a.reps, tuning if ls == "distributive" else None)
            its = res.newton_iterations[1:]
            out[ls] = (res, ms)
            extra = ""
            if ls == "distributive":
                extra = (f", GMRES its/step {gm.gmres / its.size:.1f} ({gm.gmres / max(gm.newton, 1):.1f}/Newton), "
                         f"GMRES not converged {gm.fails}, kernel CPU {kms:.2f} ms/step")
                only.append((ms, kms, its.mean()))
            print(f"{w:>16} {ls:>12}: N {res.grid_points}, {its.size} steps, {ms:7.2f} ms/step, Newton its/step "
                  f"{its.mean():5.2f}{extra}, split steps {int(np.count_nonzero(res.step_splits))}"
                  + (f", notes {[n for n in res.notes if 'grid-converged' not in n]}" if len(res.notes) > 1 else ""),
                  flush=True)
        if len(out) == 2:
            (b, tb), (x, tx) = out["reuse"], out["distributive"]
            dp, dev = agreement(x, b)
            rows.append((w, tb, tx, dp, dev, x.newton_iterations[1:].mean()))
            print(f"{w:>16}    agreement: max|dp|/pH {dp:.1e}, " + ", ".join(f"{k.split('_')[0]} {v:.1e}" for k, v in dev.items())
                  + f"; ratio {tb / tx:.2f}", flush=True)
    if rows:
        tb = np.array([r[1] for r in rows])
        tx = np.array([r[2] for r in rows])
        print(f"all windows: reuse {tb.mean():.2f} ms/step, distributive {tx.mean():.2f} ms/step "
              f"(ratio of the means {tb.mean() / tx.mean():.2f}, per window {np.min(tb / tx):.2f}-{np.max(tb / tx):.2f}); "
              f"Newton its/step {np.mean([r[5] for r in rows]):.2f}; worst agreement max|dp|/pH "
              f"{max(r[3] for r in rows):.1e}, outputs {max(max(r[4].values()) for r in rows):.1e}")
    if only:
        o = np.array(only)
        print(f"distributive, all windows: {o[:, 0].mean():.2f} ms/step (kernel CPU {o[:, 1].mean():.2f}), "
              f"Newton its/step {o[:, 2].mean():.2f}")
    print(f"uptime: {os.popen('uptime').read().strip()}")


if __name__ == "__main__":
    main(sys.argv[1:])
