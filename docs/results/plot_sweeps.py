"""Plot DTE rms and Fby rms vs mesh frequency for the up and down sweeps (paper Fig. 5 layout).

Usage: .venv/bin/python docs/results/plot_sweeps.py UP.csv DOWN.csv OUT.png [title]"""
from __future__ import annotations

import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def read(path):
    rows = list(csv.DictReader(open(path)))

    def val(v):
        return float(v == "True") if v in ("True", "False") else (float(v) if v not in ("", None) else np.nan)

    col = lambda k: np.array([val(r.get(k, "")) for r in rows])
    f = col("mesh_frequency_hz")
    o = np.argsort(f)
    return {k: col(k)[o] for k in ("mesh_frequency_hz", "dte_rms_m", "fby_rms_n", "contact_loss", "stable",
                                   "attractor_dte_rms_m", "attractor_fby_rms_n", "attractor_period")}


def main(up, down, out, title="uncoupled, T1 = 340 N m, Table 2 excitation"):
    u, d = read(up), read(down)
    fig, ax = plt.subplots(3, 1, figsize=(7.5, 9), sharex=True)
    for data, style, lab in ((u, "-o", "sweep up"), (d, "--s", "sweep down")):
        f = data["mesh_frequency_hz"]
        ax[0].plot(f, data["dte_rms_m"] * 1e6, style, ms=2.5, lw=1, label=lab)
        ax[1].plot(f, data["fby_rms_n"] * 1e-3, style, ms=2.5, lw=1, label=lab)
        ax[2].plot(f, data["contact_loss"], style, ms=2.5, lw=1, label=lab)
        bad = data["stable"] == 0
        if bad.any():
            ax[0].plot(f[bad], data["dte_rms_m"][bad] * 1e6, "rx", ms=6, label=f"{lab}: unstable period-1 orbit")
            sub = bad & np.isfinite(data["attractor_dte_rms_m"])
            if sub.any():
                ax[0].plot(f[sub], data["attractor_dte_rms_m"][sub] * 1e6, "k^", ms=5,
                           label=f"{lab}: period-{int(np.nanmax(data['attractor_period'][sub]))} attractor (all harmonics of fm/m)")
                ax[1].plot(f[sub], data["attractor_fby_rms_n"][sub] * 1e-3, "k^", ms=5, label=f"{lab}: subharmonic attractor")
    ax[0].set_ylabel(r"$(\varepsilon_d)_{rms}$ [$\mu$m]")
    ax[1].set_ylabel(r"$(F_{by})_{rms}$ [kN] (pinion)")
    ax[2].set_ylabel("contact-loss fraction")
    ax[2].set_xlabel(r"mesh frequency $f_m$ [Hz]")
    ax[0].set_title(title + "\nrms = sqrt(sum_{q=1..10} A_q^2), mean excluded", fontsize=9)
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=130)


if __name__ == "__main__":
    main(*sys.argv[1:])
