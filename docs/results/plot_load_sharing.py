"""Load-sharing model (potential energy + fillet foundation, 10 um tip relief from the pitch point)
against Table 2: per-pair static loads W_T^s, mesh stiffness and loaded static TE over one mesh cycle.

Usage: .venv/bin/python docs/results/plot_load_sharing.py OUT.png"""
from __future__ import annotations

import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from tribodyn.core.config import Config  # noqa: E402
from tribodyn.core.excitation import compare_with_table2, load_sharing, table2_excitation  # noqa: E402


def main(out):
    cfg = Config()
    tau = np.arange(1024) / 1024
    ls = load_sharing(cfg, tau)
    t2 = table2_excitation(cfg)
    fig, ax = plt.subplots(3, 1, figsize=(7, 8.5), sharex=True)
    for j in range(ls.pair_load_n.shape[0]):
        ax[0].plot(tau, ls.pair_load_n[j], label=f"pair {j} (s = tau + {j})")
    ax[0].axhline(ls.mesh_force_n, color="k", lw=0.8, ls=":", label="T1 / rb1")
    ax[0].set_ylabel("W_T^s [N]")
    ax[1].plot(tau, ls.loaded_stiffness_n_per_m * 1e-8, label="model: sum of loaded pair stiffnesses")
    ax[1].plot(tau, t2.stiffness(tau) * 1e-8, "--", label="Table 2 km")
    ax[1].set_ylabel("km [1e8 N/m]")
    ax[2].plot(tau, ls.loaded_te_m * 1e6, label="model: loaded static TE")
    ax[2].plot(tau, (ls.mesh_force_n / t2.stiffness(tau) + t2.static_te(tau)) * 1e6, "--", label="Table 2: W/km + eps_s")
    ax[2].set_ylabel("loaded TE [um]")
    ax[2].set_xlabel("cycle position tau (0: a pair enters at the SAP)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    ax[0].set_title("T1 = 340 N m; potential-energy pair stiffness + fillet foundation (bore 25 mm assumed)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=130)
    print(json.dumps(compare_with_table2(cfg), indent=1))


if __name__ == "__main__":
    main(*sys.argv[1:])
