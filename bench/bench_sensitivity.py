"""How smooth is the rough EHL map that the Eq. 12 loop iterates? (issues 4, 5). Not a test: prints figures.

    python -m bench sensitivity

Rough engagements (Rq 0.3 um, 90 C, the reduced grid of tests/test_coupling.py: 128 nodes, dx <= 8 um,
the time step rule dt = dx / max|u|) on the uncoupled dynamics' kinematics at 3000 and 1450 Hz, with
both complementarity formulations (ehl.complementarity: fischer_burmeister, the default for rough
surfaces, and active_set), then the same with the tooth load scaled by 1 + d for d = 1e-9, 1e-7, 1e-5, 1e-3
on the base engagement's grid and time steps (as the Eq. 12 loop's feedbacks run, `discretization=`),
and d = 1e-3 once more on a discretisation chosen afresh (as they ran until session 8). Prints the largest
change of Fs, cm and p_max over the steps (relative to their peak), its rms, the first step changed by
more than 1e-3 and how many steps were split differently. A smooth map changes in proportion to d.

Session 8: d <= 1e-5 never changed the time-step count or the grid, so the figures below measured a
map on a fixed discretisation. The loop's feedbacks move the loads and speeds by 1e-3 .. 1e-2, which
did change them (2900 Hz Rq 0.66 um: 1137 <-> 1138 steps): that, not the map below, was the rough
loop's stall. Fresh runs are on different time steps, so they are compared at the same positions s
(interpolated). Measured (session 8, 343 s beside two other jobs): Fischer-Burmeister, kept
discretisation, in proportion up to d = 1e-3 (3000 Hz: Fs max 1.1e-8, 1.1e-6, 1.1e-4, 1.0e-2 of its peak for
d = 1e-9 .. 1e-3; 1450 Hz: 3.6e-9 .. 3.6e-3); a fresh one at d = 1e-3: Fs max 42 % (rms 2.9 %) at 3000 Hz
although the step count (927) and N (153) stayed the same (dx moved by 5e-4 and resampled the roughness,
whose 8 um cutoff these 6.4 um cells barely resolve), 83 % (rms 12 %) at 1450 Hz (934 steps instead of 929).
The active set on the kept discretisation: proportional to 1e-5, then Fs 8.9 % (3000 Hz) and 25 % (1450 Hz)
at d = 1e-3.

Measured (session 5, after the gap predictor and its plain-start retry, 229 s): the same figures
(Fischer-Burmeister 3000 Hz: Fs 6.9e-7, 6.9e-5, 6.7e-3; 1450 Hz: 2.5e-6, 2.5e-4, 2.7e-2), with 2 and
9 split steps instead of 51-73, and 17-26 s / 30-37 s an engagement (with other jobs on the machine)
instead of 27 / 44 s. Without the retry
one 1450 Hz step (258) failed every split from the predicted start at d = 1e-7 and was solved by the
active-set fallback: Fs jumped 2.4e-2 there.
Measured (session 4, 358 s): Fischer-Burmeister changes in proportion over the whole range at both
frequencies (3000 Hz: Fs max 6.9e-7, 6.9e-5, 6.7e-3 of its peak for d = 1e-9, 1e-7, 1e-5, a gain of
690; 1450 Hz: 2.5e-6, 2.5e-4, 2.7e-2, gain 2500; h_min 5.0 nm = h_c), although the splits differ at
6-62 steps: a split step ends on its own equations. The active set jumps at d = 1e-7 (3000 Hz: Fs
56 % from step 514; 1450 Hz: Fs 7.7 %, p_max 11 % from step 257; h_min -0.75 and -0.58 um).

Measured with the active set (session 3, after 3e0950c, 62 s): 3000 Hz changes in proportion for d = 1e-9, 1e-8 (Fs
max 1.6e-7, 1.6e-6: a gain of 160), then jumps at d = 1e-7 (Fs 56 % of its peak at one step, from
step 514 on); 1450 Hz jumps at d = 1e-8 already (Fs 4 %, p_max 9 % from step 257 on: a node held at
p = 0 between interpenetrating asperities in one solution is loaded in the other). The map is
piecewise smooth; its switches are why the rough Eq. 12 loop stalls at some points. (Before
3e0950c, 3000 Hz was proportional up to d = 1e-6: which branch a step takes is incidental.)
"""
from __future__ import annotations

import dataclasses

import numpy as np

from tribodyn.core import ehl
from tribodyn.core.config import load_config
from tribodyn.core.coupling import dynamics_step

REDUCED = {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64, "ehl.rough_cells_per_step": 1.0,
           "roughness.kind": "synthetic", "roughness.rq_m": 0.3e-6, "operating.temperature_c": 90.0}
FIELDS = ("sliding_friction_n", "mesh_damping_ns_per_m", "p_max_pa")


def main():
    for comp in ("fischer_burmeister", "active_set"):
        for f_hz in (3000.0, 1450.0):
            cfg = load_config(None, dict(REDUCED, **{"operating.mesh_frequency_hz": f_hz,
                                                     "ehl.complementarity": comp}))
            _, kin = dynamics_step(cfg, None)

            def run(scale, disc=None):
                k2 = dataclasses.replace(kin, load_n=kin.load_n * scale)
                return ehl.solve_engagement(k2, cfg.lubricant_state(), cfg.roughness, cfg.gear, cfg.ehl,
                                            discretization=disc)

            base = run(1.0)
            print(f"{comp}: {f_hz:g} Hz, Rq 0.3 um, 90 C: {len(base.time_s)} EHL steps, N = {base.grid_points}, "
                  f"{int((base.step_splits > 0).sum())} split steps, {base.elapsed_s:.1f} s, "
                  f"h_min {np.nanmin(base.h_min_m):.2e} m", flush=True)
            for d, kept in ((1e-9, True), (1e-7, True), (1e-5, True), (1e-3, True), (1e-3, False)):
                r = run(1.0 + d, base.discretization if kept else None)
                cols = []
                for name in FIELDS:
                    x = getattr(base, name)
                    y = np.interp(base.engagement_position, r.engagement_position, getattr(r, name))
                    rel = np.abs(y - x) / np.abs(x).max()
                    first = int(np.argmax(rel > 1e-3)) if (rel > 1e-3).any() else None
                    cols.append(f"{name.split('_')[0]} max {rel.max():.1e} rms {np.sqrt(np.mean(rel**2)):.1e}"
                                f" first>1e-3 {first if first is not None else '-'}")
                same = r.time_s.shape == base.time_s.shape
                split = int((r.step_splits != base.step_splits).sum()) if same else "-"
                print(f"  load x (1 + {d:.0e}), {'kept' if kept else 'fresh'} discretisation ({len(r.time_s)} steps, "
                      f"N = {r.grid_points}): " + " | ".join(cols) + f" | splits differ at {split} steps", flush=True)


if __name__ == "__main__":
    main()
