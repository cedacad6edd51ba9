"""How smooth is the rough EHL map that the Eq. 12 loop iterates? (issues 4, 5). Not a test: prints figures.

    python -m bench sensitivity

One rough engagement (3000 Hz, Rq 0.3 um, 90 C, the reduced grid of tests/test_coupling.py: 128
nodes, dx <= 8 um, 100 time steps) on the uncoupled dynamics' kinematics, then the same with the
tooth load scaled by 1 + 1e-6 and 1 + 1e-4. Prints the relative change of Fs, cm and p_max (largest
over the steps and of the mean). A map the loop can converge on to e = 1e-5 changes by ~1e-6 for a
1e-6 input change; measured: Fs by 38 % at one step, cm 0.9 % and p_max 4.6 % on the mean (the
contact-film threshold makes the rough discrete solution non-unique; smoothing only the friction
and damping sums across it did not remove the stall of the loop).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from tribodyn.core import ehl
from tribodyn.core.config import load_config
from tribodyn.core.coupling import dynamics_step

REDUCED = {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64,
           "ehl.steps_per_engagement": 100, "operating.mesh_frequency_hz": 3000.0,
           "roughness.kind": "synthetic", "roughness.rq_m": 0.3e-6}


def main():
    cfg = load_config(None, REDUCED)
    _, kin = dynamics_step(cfg, None)

    def run(scale):
        k2 = dataclasses.replace(kin, load_n=kin.load_n * scale)
        return ehl.solve_engagement(k2, cfg.lubricant_state(), cfg.roughness, cfg.gear, cfg.ehl)

    base = run(1.0)
    for d in (1e-6, 1e-4):
        r = run(1.0 + d)
        for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "p_max_pa"):
            x, y = getattr(base, name), getattr(r, name)
            print(f"load x (1 + {d:g}): {name}: max step change {np.abs(y - x).max() / np.abs(x).max():.2e} "
                  f"of its peak, mean change {abs(y.mean() - x.mean()) / abs(x.mean()):.2e}")
        print(f"  steps split differently: {int((r.step_splits != base.step_splits).sum())} of {len(base.time_s)}")


if __name__ == "__main__":
    main()
