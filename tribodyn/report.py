"""`tribodyn report`: the paper's Figs 5-12 redone, and the DESIGN §2 claims checked.

Computes (or reloads from OUT/data/*.npz) the coupled sweeps and time histories, writes PNG
figures and OUT/report.md: each claim beside tribodyn's number, the tolerance used and pass/fail.
matplotlib (extra `tribodyn[report]`) is imported only here.
"""
from __future__ import annotations

import dataclasses
import json
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tribodyn.core.config import Config, Roughness, load_config
from tribodyn.core.geometry import mesh_geometry
from tribodyn.core.study import CachedPoint, FailedPoint, PointCache, coupled_point, coupled_sweep, default_executor
from tribodyn.core.sweep import progress_bar, sweep_frequencies

ROUGHNESS_UM = (0.0, 0.3, 0.66)
HISTORY_FREQS = (1450.0, 2150.0, 3000.0)
TEMPERATURES = (30.0, 60.0, 90.0)


@dataclass(frozen=True)
class Plan:
    step_hz: float
    overrides: dict
    label: str
    roughness_um: tuple = ROUGHNESS_UM
    temperature_sweeps: bool = True
    rough_from_hz: float = 500.0          # rough sweeps start here (the smooth one at 500 Hz)
    temperature_hz: tuple | None = None   # frequencies of the 30 / 60 C sweeps (None: the sweep's) ...
    temperature_step_hz: float | None = None   # ... or their step over 500-3500 Hz (None: the plan's; --step sets both)
    history_rq: tuple = (0.0, 0.66)       # surfaces of the time histories (Figs 6-9, 12)
    rough_history_hz: tuple = HISTORY_FREQS   # frequencies of the rough ones
    # rough-friction grid convergence: coupled points (fm, Rq um, T C), each at every ehl.max_dx_m of convergence_dx_m
    convergence_points: tuple = ()
    convergence_dx_m: tuple = ()


# the rough points whose Fs, cm and Fbx the full plan recomputes at dx 1, 0.5 and 0.35 um
CONVERGENCE_POINTS = ((1700.0, 0.66, 90.0), (3000.0, 0.66, 90.0), (1700.0, 0.3, 90.0))
CONVERGENCE_DX_M = (1.0e-6, 0.5e-6, 0.35e-6)
# `--grid reduced`: the reduced grid of tests/test_coupling.py and the rough plan, for trying a plan out;
# the convergence cells scale with it (8, 4, 2.8 um)
REDUCED_GRID = {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64,
                "coupling.max_iterations": 12, "ehl.rough_cells_per_step": 1.0}
REDUCED_DX_SCALE = 8.0

PLANS = {
    # Every claim: smooth, Rq 0.3 and 0.66 um 500-3500 Hz at 90 C, Rq 0.3 um at 30 and 60 C, the time
    # histories of Figs 6-9 and 12, and the rough-friction grid convergence: about 130 rough points of
    # about a minute of CPU each, and 9 convergence points of up to about 10 (docs/performance.md).
    # The 30 and 60 C sweeps (Fig. 10b) take 200 Hz steps: their claim is read at 1700 Hz, on both grids.
    "full": Plan(100.0, {}, "paper resolution: 100 Hz steps (the 30 and 60 C sweeps 200 Hz), 1024 EHL nodes "
                 "(rough: dx <= 1 um), 256 positions a cycle; all surfaces and temperatures; rough-friction "
                 "convergence at dx 1, 0.5, 0.35 um",
                 temperature_step_hz=200.0, convergence_points=CONVERGENCE_POINTS,
                 convergence_dx_m=CONVERGENCE_DX_M),
    "quick": Plan(250.0, {"ehl.grid_points": 256, "ehl.max_dx_m": 3e-6, "dynamics.positions_per_cycle": 64},
                  "quick: 250 Hz steps, 256 EHL nodes, 64 positions a cycle"),
    # Rough engagements take tens of minutes at the paper's resolution (docs/performance.md), so this
    # plan computes the smooth surfaces only, at the paper's resolution; "rough" below computes the
    # rough ones on a reduced grid.
    "smooth": Plan(100.0, {}, "smooth surfaces only, paper resolution: 100 Hz steps, 1024 EHL nodes, "
                   "256 positions a cycle", (0.0,), False),
    # The rough half on the reduced grid of tests/test_coupling.py. Not the paper's resolution: 8 um
    # cells against the 1 um the roughness needs (issue 4). Below 1100 Hz the plain Eq. 12 loop
    # contracts slowly, so the default coupling.acceleration "auto" switches to Anderson there
    # (docs/performance.md).
    # ehl.rough_cells_per_step 1 as in the tests' reduced grid (tests/test_coupling.py SMALL says why)
    "rough": Plan(300.0, {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64,
                          "coupling.max_iterations": 12, "ehl.rough_cells_per_step": 1.0},
                  "reduced grid, 300 Hz steps: smooth, Rq 0.3 and 0.66 um 500-3500 Hz, 30 and 60 C "
                  "(Rq 0.3) at 1400, 1700, 2000 Hz; 128 EHL nodes (dx <= 8 um), 64 positions a cycle, "
                  "the Eq. 12 loop (plain; Anderson once a feedback cuts the residual less than 3x), at most 12 feedbacks",
                  (0.0, 0.3, 0.66), True, rough_from_hz=500.0, temperature_hz=(1400.0, 1700.0, 2000.0),
                  rough_history_hz=(3000.0,)),
}


# the claims a smooth 500-3500 Hz sweep decides (the sensitivity plan checks them on uncoupled sweeps)
SMOOTH_SWEEP_CLAIMS = ("DTE rms peak near 1450 Hz (smooth)", "DTE rms peak near 3000 Hz (smooth)",
                       "3000 Hz DTE peak larger than the 1450 Hz peak", "Fby rms peaks at 1450 and 3000 Hz (smooth)",
                       "No apparent separation (contact loss) at 340 N m")


def plan_variant(plan: Plan, grid: str = "plan", step_hz: float | None = None) -> Plan:
    """`plan` on the reduced grid (grid "reduced": the convergence cells scaled by REDUCED_DX_SCALE) and/or
    with another sweep step; the label says so."""
    if grid == "plan" and step_hz is None:
        return plan
    label, ov, dx = plan.label, dict(plan.overrides), plan.convergence_dx_m
    if grid == "reduced":
        ov.update(REDUCED_GRID)
        dx = tuple(d * REDUCED_DX_SCALE for d in dx)
        label += ("; run on the reduced grid instead (128 EHL nodes, dx <= 8 um, 1 cell a step, 64 positions a cycle"
                  + ("; convergence at dx " + ", ".join(f"{d * 1e6:g}" for d in dx) + " um" if dx else "") + ")")
    step = plan.step_hz if step_hz is None else float(step_hz)
    if step_hz is not None:
        label += f"; {step:g} Hz steps (every sweep)"
    t_step = plan.temperature_step_hz if step_hz is None else None
    return dataclasses.replace(plan, step_hz=step, overrides=ov, label=label, convergence_dx_m=dx,
                               temperature_step_hz=t_step)


# What was checked behind each claim tribodyn fails (shown beside the numbers when the claim fails).
# Numbers that come from other runs than the report's name their command; the rest are read from
# the report's data (_checked), so that they follow the solver.
# The calibrated_cm100 preset's rough peak cm (3000 Hz, Rq 0.66 um, 90 C, the paper's resolution)
CM100_ROUGH_CMD = ("tribodyn solve --mesh-frequency 3000 --rq 0.66 --set "
                   "lubricant.pressure_viscosity=calibrated_cm100 --json")
CM100_ROUGH_NS_PER_M = 928.2
CM100_SMOOTH_NS_PER_M = 100.0
# 1700 Hz, Rq 0.3 um coupled points at dx 0.5 um, 30 and 60 C: Fbx rms [N] (docs/performance.md; 90 C is
# the report's own grid-convergence point)
FBX_T_DX05_N = {30: 271.7, 60: 37.3}
FBX_T_DX05_CMD = ("tribodyn solve --mesh-frequency 1700 --rq 0.3 --temperature T --set ehl.max_dx_m=5e-7 --json")
# max|Fr| of the coupled 3000 Hz, Rq 0.66 um point at dx 0.5 um [N] (docs/performance.md)
FR_ROUGH_DX05_N = 10.4

DISAGREEMENTS = {
    "cm at 3000 Hz, smooth": (
        "Checked: Eq. 10c's terms (units, cell area dx times face width, eta* = eta/cosh(tau_m/tau0), the per-pair "
        "peak) and, with an independent steady line-contact solver on the same domain, cm within 2.5 % of "
        "tribodyn's. cm hinges on the pressure-viscosity coefficient, which the paper does not print: the "
        "calibrated_cm100 preset (alpha x 1.98, 10.18 GPa^-1 at 90 C) gives 100 N s/m (docs/config.md; "
        "Sensitivity below)."),
    "cm at 3000 Hz, Rq 0.66": (
        "Checked: the same Eq. 10c sums as the smooth claim, {grid}. {cm_rise}The level hinges on alpha as the "
        f"smooth one does. At the paper's resolution with the calibrated_cm100 preset (smooth "
        f"{CM100_SMOOTH_NS_PER_M:.0f} N s/m by construction) the rough peak is {CM100_ROUGH_NS_PER_M:.0f} N s/m, "
        f"{CM100_ROUGH_NS_PER_M / CM100_SMOOTH_NS_PER_M:.1f}x the smooth (`{CM100_ROUGH_CMD}`). The rough "
        "friction's grid convergence is below."),
    "Fbx rms at 1700 Hz rises with roughness": (
        "Checked: the three surfaces' DTE curves overlap (the claim above), so Fbx follows the friction forces, and "
        "rough friction is not grid-converged at the default dx 1 um. {fbx_refined}It also hinges on alpha "
        "(Sensitivity)."),
    "Rq 0.3: Fbx rms at 1700 Hz lowest at 60 C": (
        "Checked: from 30 to 60 C Fbx falls with the viscosity, as in the paper; from 60 to 90 C, where the paper's "
        "boundary friction raises it again as the film thins, tribodyn's keeps falling, here{fbx_t_fine}. On the "
        "reduced grid the claim holds at the defaults (the Sensitivity section says under which mu_b), where "
        "grid-scale asperity contacts inflate the boundary friction."),
    "|Fr| << |Fs| (3000_0.0": (
        "Checked: an independent steady solver gives Fr within 0.5 %. The plain ratio holds a one-sample Fr spike "
        "where the pair's load jumps (s = eps - 1); the ratio without it is shown beside. Fr/Fs falls as alpha "
        "rises (Sensitivity below)."),
    "|Fr| << |Fs| (3000_0.66": (
        "Checked: {fr_rough}The Sensitivity section's alpha study covers the smooth surfaces only."),
    "No apparent separation": (
        "Checked: the uncoupled dynamics with exactly these inputs separates near both peaks on 10 Hz sweeps up "
        "and down (docs/results/README.md), as DESIGN §2 expects from an independent check; the Sensitivity "
        "section tries the unprinted dynamics inputs (Table 2 convention, m, J, ct)."),
}


def _checked(data: dict) -> dict:
    """The report's own numbers quoted in DISAGREEMENTS ({name: sentence}; "" where the plan did not
    compute them)."""
    h, conv = data.get("histories", {}), (data.get("convergence") or {}).get("rows", {})
    reduced = "reduced grid" in data.get("plan", "")
    out = {"cm_rise": "", "fbx_refined": "", "fr_rough": "", "fbx_t_fine": "",
           "grid": "on the reduced grid (dx <= 8 um)" if reduced else "at the paper's resolution (dx 1 um)"}

    def peak(key, name):
        return max(abs(float(x)) for x in np.asarray(h[key][name]).ravel())
    if "3000_0.66_90" in h and "3000_0.0_90" in h:
        cm_r, cm_s = peak("3000_0.66_90", "engagement_cm"), peak("3000_0.0_90", "engagement_cm")
        out["cm_rise"] = (f"Roughness raises tribodyn's peak cm {cm_r / cm_s:.0f}x over the smooth one at 3000 Hz, "
                          f"90 C ({cm_r:.0f} against {cm_s:.1f} N s/m), the paper 30x (3000 against 100): the rise "
                          "holds. ")
        fs_r, fr_r = peak("3000_0.66_90", "engagement_fs"), peak("3000_0.66_90", "engagement_fr")
        fr_s = peak("3000_0.0_90", "engagement_fr")
        fine = refinement(data, 3000, "0.66")
        half = conv.get("3000_0.66_90_dx0.5")
        refined = (f"; under refinement max|Fs| falls to {fine[-1]['fs_max_n']:.3g} N at dx "
                   f"{fine[-1]['dx_m'] * 1e6:g} um (table below)" if len(fine) >= 2 else "")
        if half is not None:
            refined += (f", while max|Fr| at dx 0.5 um is {FR_ROUGH_DX05_N:.1f} N (docs/performance.md): there the "
                        f"ratio is {FR_ROUGH_DX05_N / half['fs_max_n']:.1f}, so the claim fails on the finer grid too")
        out["fr_rough"] = (f"rough max|Fr| is {fr_r:.1f} N against {fr_s:.1f} N smooth (the rolling term h/2 dp/dx "
                           f"over the asperity pressure gradients) and max|Fs| {fs_r:.1f} N{refined}. "
                           + ("" if reduced else "At the paper's resolution the narrower contact open width 1 passed "
                              "this claim (0.160) on grid-scale contact spikes of Fs (max|Fs| 70.3 N at dx 1 um, "
                              "4.05 N at dx 0.35 um; docs/performance.md). "))
    rows = {rq: refinement(data, 1700, rq) for rq in ("0.3", "0.66")}
    smooth = data.get("sweeps", {}).get("0.0")
    if all(len(v) >= 2 for v in rows.values()) and smooth is not None:
        f = np.asarray(smooth["mesh_frequency_hz"])
        fbx_s = float(np.asarray(smooth["fbx_rms_n"])[int(np.argmin(np.abs(f - 1700.0)))])
        last = {rq: v[-1] for rq, v in rows.items()}
        ch = {rq: last_change(v, "fs_max_n") for rq, v in rows.items()}
        below = all(r["fbx_rms_n"] < fbx_s for r in last.values())
        out["fbx_refined"] = (
            f"The grid-convergence table below refines the 1700 Hz points: at dx {last['0.3']['dx_m'] * 1e6:g} um Fbx "
            f"rms is {last['0.3']['fbx_rms_n']:.1f} N (Rq 0.3) and {last['0.66']['fbx_rms_n']:.1f} N (Rq 0.66) against "
            f"{fbx_s:.1f} N smooth" + (", so refinement takes the rough Fbx below the smooth one rather than above it"
                                       if below else "")
            + f"; max|Fs| moves {ch['0.3']:.0%} (Rq 0.3) and {ch['0.66']:.0%} (Rq 0.66) over the last refinement"
            + (": at Rq " + " and ".join(f"{rq} um" for rq in ("0.3", "0.66") if ch[rq] > 0.1)
               + " the peak friction is not settled on any grid computed here" if max(ch.values()) > 0.1 else "")
            + ". ")
    t90 = conv.get("1700_0.3_90_dx0.5")
    if t90 is not None:
        v = [FBX_T_DX05_N[30], FBX_T_DX05_N[60], t90["fbx_rms_n"]]
        out["fbx_t_fine"] = (f" and at dx 0.5 um ({' > '.join(f'{x:.1f}' for x in v)} N at 30 / 60 / 90 C; 30 and 60 C: "
                             f"`{FBX_T_DX05_CMD}`)")
    return out


def disagreement(claim: str, data: dict) -> str | None:
    """What was checked behind a failed claim (DISAGREEMENTS, with the report's numbers filled in)."""
    for prefix, text in DISAGREEMENTS.items():
        if claim.startswith(prefix):
            return text.format(**_checked(data))
    return None


class NotComputed(KeyError):
    """A claim's data is missing: a plan without it, or a point whose solver failed."""


def _cfg(base: Config, rq_um: float = 0.0, t_c: float = 90.0, f_hz: float | None = None) -> Config:
    op = dataclasses.replace(base.operating, temperature_c=t_c,
                             mesh_frequency_hz=f_hz or base.operating.mesh_frequency_hz)
    return base.replace(roughness=Roughness.from_rq(rq_um * 1e-6, base.roughness.seed), operating=op)


def _rows(sweep) -> dict:
    keys = ("mesh_frequency_hz", "dte_rms_m", "fby_rms_n", "fbx_rms_n", "contact_loss", "converged", "iterations",
            "residual", "cm_max_ns_per_m")
    out = {k: [float(r[k]) for r in sweep.rows] for k in keys}
    out["error"] = [r.get("error", "") for r in sweep.rows]
    out["elapsed_s"] = [float(r.get("elapsed_s", float("nan"))) for r in sweep.rows]
    out["cpu_s"] = [float(r.get("cpu_s", float("nan"))) for r in sweep.rows]
    # read back from the cache: solved by an earlier run, so outside this run's wall time
    out["cached"] = [bool(getattr(r, "cached", False)) for r in sweep.results]
    return out


def _converged(rows: dict, key: str) -> np.ndarray:
    """A sweep column with the points that did not converge (or failed) as NaN."""
    v = np.asarray(rows[key], dtype=float)
    return np.where(np.asarray(rows["converged"], dtype=float) > 0, v, np.nan)


def _pair_hist(res) -> dict:
    g = mesh_geometry(res.config.gear)
    tau = np.asarray(res.dynamics.cycle_position)
    r1 = np.stack([g.r1_at(tau + j) for j in range(res.pairs.in_contact.shape[0])])
    r2 = np.stack([g.r2_at(tau + j) for j in range(res.pairs.in_contact.shape[0])])
    p = res.pairs
    return {"tau": tau.tolist(), "fs": p.sliding_friction_n.tolist(), "fr": p.rolling_friction_n.tolist(),
            "cm": p.mesh_damping_ns_per_m.tolist(), "in_contact": p.in_contact.tolist(),
            "r1": r1.tolist(), "r2": r2.tolist(), "wt": p.tooth_force_n.tolist(),
            "dte": np.asarray(res.dynamics.dte_m).tolist(), "summary": {k: v for k, v in res.summary().items()},
            "pitch_position": g.pitch_position, "contact_ratio": g.contact_ratio,
            "engagement_position": np.asarray(res.lubrication.engagement_position).tolist(),
            "engagement_cm": np.asarray(res.lubrication.mesh_damping_ns_per_m).tolist(),
            "engagement_fs": np.asarray(res.lubrication.sliding_friction_n).tolist(),
            "engagement_fr": np.asarray(res.lubrication.rolling_friction_n).tolist()}


def _reusable(partial: dict | None, plan: Plan, group: str, key: str, freqs) -> dict | None:
    """A sweep of an interrupted run of the same plan settings that covers `freqs` (resume)."""
    if not partial or partial.get("overrides") != plan.overrides:
        return None
    rows = partial.get(group, {}).get(key)
    if rows is None or not set(np.round(freqs, 6)) <= set(np.round(rows["mesh_frequency_hz"], 6)):
        return None
    return rows


def temperature_frequencies(plan: Plan) -> np.ndarray:
    """The mesh frequencies of the plan's 30 and 60 C sweeps."""
    if plan.temperature_hz:
        return np.asarray(plan.temperature_hz, float)
    return sweep_frequencies(500.0, 3500.0, plan.temperature_step_hz or plan.step_hz, "up")


def history_jobs(plan: Plan, base: Config) -> dict:
    """The time-history points of a plan, {"<fm>_<Rq>_<T>": Config}: its history surfaces that it
    also sweeps (a smooth-only plan computes no rough point), at 90 C and at 3000 Hz, 30 and 60 C."""
    hist_rq = [rq for rq in plan.history_rq if rq in plan.roughness_um]
    jobs = {}
    for f in HISTORY_FREQS:
        for rq in hist_rq:
            if rq == 0 or f in plan.rough_history_hz:
                jobs[f"{f:g}_{rq}_90"] = _cfg(base, rq, 90.0, f)
    for t_c in TEMPERATURES[:-1]:
        for rq in hist_rq:
            jobs[f"3000_{rq}_{t_c:g}"] = _cfg(base, rq, t_c, 3000.0)
    return jobs


def convergence_jobs(plan: Plan, base: Config) -> dict:
    """The rough-friction grid-convergence points, {"<fm>_<Rq>_<T>_dx<dx um>": Config}."""
    jobs = {}
    for f, rq, t_c in plan.convergence_points:
        for dx in plan.convergence_dx_m:
            c = _cfg(base, rq, t_c, f)
            jobs[f"{f:g}_{rq}_{t_c:g}_dx{dx * 1e6:g}"] = c.replace(ehl=dataclasses.replace(c.ehl, max_dx_m=dx))
    return jobs


def _convergence_row(res, dx_m: float) -> dict:
    s = res.summary()
    lub = res.lubrication
    return {"dx_m": dx_m, "grid_points": int(res.engagement.grid_points) if res.engagement is not None else 0,
            "fs_max_n": float(np.max(np.abs(lub.sliding_friction_n))), "cm_max_ns_per_m": float(s["cm_max_ns_per_m"]),
            "fbx_rms_n": float(s["fbx_rms_n"]), "converged": bool(s["converged"]), "iterations": int(s["iterations"]),
            "elapsed_s": float(s.get("elapsed_s", float("nan")))}


def _points(pool, jobs: dict, cache: PointCache | None, context: str, convert, log) -> tuple[dict, dict]:
    """Independent coupled points on `pool`, each kept in `cache` as convert(result) once solved:
    ({key: converted}, {key: error})."""
    keys = {k: PointCache.key(c, (context,)) for k, c in jobs.items()} if cache is not None else {}
    found = {k: cache.get(keys[k]) for k in jobs} if cache is not None else {}
    futs = {k: pool.submit(coupled_point, c, None, True) for k, c in jobs.items() if found.get(k) is None}
    out, errors = {}, {}
    bar = progress_bar(log)
    for n, k in enumerate(jobs):
        if k in futs:
            r = futs[k].result()
            item = {"error": r.error} if isinstance(r, FailedPoint) else {"value": convert(k, r)}
            if cache is not None:
                cache.put(keys[k], item)
        else:
            item, r = found[k], CachedPoint({})
        if "error" in item:
            errors[k] = item["error"]
        else:
            out[k] = item["value"]
        bar(n + 1, len(jobs), jobs[k].operating.mesh_frequency_hz, r)
    return out, errors


def compute(plan: Plan, workers: int, log=sys.stderr, checkpoint=None, partial: dict | None = None,
            executor=None, cache: PointCache | None = None) -> dict:
    """The plan's sweeps, time histories and grid-convergence points; checkpoint(data) after each sweep;
    sweeps found in `partial` (an interrupted run with the same overrides) are reused, and every point
    found in `cache` (one file a finished point) is not solved again. executor: any
    concurrent.futures Executor (a process pool of `workers` by default, or a Dask cluster's)."""
    checkpoint = checkpoint or (lambda d: None)
    base = load_config(None, plan.overrides)
    freqs = sweep_frequencies(500.0, 3500.0, plan.step_hz, "up")
    data: dict = {"plan": plan.label, "overrides": plan.overrides, "sweeps": {}, "histories": {},
                  "temperature_sweeps": {}, "timing_s": {}, "workers": workers}
    if partial:
        data["timing_s"].update(partial.get("timing_s", {}))
    pool = executor if executor is not None else default_executor(workers)
    try:
        for rq in plan.roughness_um:
            f_rq = freqs if rq == 0 else freqs[freqs >= plan.rough_from_hz - 1e-9]
            old = _reusable(partial, plan, "sweeps", str(rq), f_rq)
            if old is not None:
                log.write(f"sweep Rq = {rq} um, 90 C: reused from the interrupted run\n")
                data["sweeps"][str(rq)] = old
                continue
            t0 = time.time()
            log.write(f"sweep Rq = {rq} um, 90 C\n")
            s = coupled_sweep(_cfg(base, rq), f_rq, executor=pool, progress=progress_bar(log), cache=cache)
            data["sweeps"][str(rq)] = _rows(s)
            data["timing_s"][f"sweep_rq{rq}"] = time.time() - t0
            checkpoint(data)
        if plan.temperature_sweeps:
            f_t = temperature_frequencies(plan)
            for t_c in TEMPERATURES[:-1]:
                old = _reusable(partial, plan, "temperature_sweeps", str(t_c), f_t)
                if old is not None:
                    data["temperature_sweeps"][str(t_c)] = old
                    continue
                log.write(f"sweep Rq = 0.3 um, {t_c:g} C\n")
                t0 = time.time()
                s = coupled_sweep(_cfg(base, 0.3, t_c), f_t, executor=pool, progress=progress_bar(log), cache=cache)
                data["temperature_sweeps"][str(t_c)] = _rows(s)
                data["timing_s"][f"sweep_rq0.3_{t_c:g}C"] = time.time() - t0
                checkpoint(data)
            data["temperature_sweeps"]["90.0"] = data["sweeps"]["0.3"]
        jobs = history_jobs(plan, base)
        log.write(f"time histories: {len(jobs)} points\n")
        t0 = time.time()
        data["histories"], data["errors"] = _points(pool, jobs, cache, "history", lambda k, r: _pair_hist(r), log)
        data["timing_s"]["histories"] = time.time() - t0
        for k, e in data["errors"].items():
            log.write(f"  {k}: solver failed: {e}\n")
        conv = convergence_jobs(plan, base)
        if conv:
            log.write(f"rough-friction grid convergence: {len(conv)} points\n")
            t0 = time.time()
            rows, errs = _points(pool, conv, cache, "convergence",
                                 lambda k, r: _convergence_row(r, r.config.ehl.max_dx_m), log)
            data["convergence"] = {"points": [list(p) for p in plan.convergence_points], "rows": rows}
            data["errors"].update(errs)
            data["timing_s"]["convergence"] = time.time() - t0
    finally:
        if executor is None:
            pool.shutdown()
    return data


# ----------------------------------------------------------------------------- claims

# Half-width [mesh periods] of the windows around the load transfers left out of the robust Fr/Fs ratio:
# the pair's load jumps at s = eps - 1 (double -> single contact) and s = 1 (single -> double); the
# transient EHL answers the jump with a Fr spike that decays over ~5 samples of a 256-position cycle
# (3000 Hz, smooth, 90 C: 3.53 N at s = 0.758 against about 1.5 N either side)
LOAD_TRANSFER_WINDOW = 0.02


def fr_fs_ratios(s, fs, fr, contact_ratio=None) -> tuple[float, float, int]:
    """(max|Fr|/max|Fs| over the engagement, the same without the samples within LOAD_TRANSFER_WINDOW of
    the load transfers, how many samples that leaves out). Without a contact ratio both are the plain one."""
    s, fs, fr = (np.asarray(a, float) for a in (s, fs, fr))
    plain = float(np.max(np.abs(fr)) / max(np.max(np.abs(fs)), 1e-30))
    if contact_ratio is None:
        return plain, plain, 0
    near = np.zeros(s.shape, bool)
    for s_t in (float(contact_ratio) - 1.0, 1.0):
        near |= np.abs(s - s_t) <= LOAD_TRANSFER_WINDOW
    keep = ~near
    if not keep.any():
        return plain, plain, 0
    robust = float(np.max(np.abs(fr[keep])) / max(np.max(np.abs(fs[keep])), 1e-30))
    return plain, robust, int(near.sum())


def _peak(f, y, lo, hi):
    f, y = np.asarray(f), np.asarray(y)
    m = (f >= lo) & (f <= hi)
    i = int(np.argmax(np.where(m & np.isfinite(y), y, -np.inf)))
    return float(f[i]), float(y[i])


def claims(data: dict) -> list[dict]:
    """Each DESIGN §2 claim with tribodyn's number; a claim whose data the plan did not compute
    is listed as "not computed" (pass = None), never as passed."""
    out = []

    def add(claim, value, expected, tol, ok):
        out.append({"claim": claim, "tribodyn": value, "paper": expected, "tolerance": tol, "pass": bool(ok)})

    def section(fn, names):
        """fn adds its claims; if it stops for missing data, the names it did not reach read 'not computed'."""
        start = len(out)
        try:
            fn()
        except (NotComputed, KeyError) as exc:
            why = exc.args[0] if isinstance(exc, NotComputed) else "plan without these surfaces/temperatures"
            done = [r["claim"] for r in out[start:]]
            for n in names:
                if not any(c.startswith(n) for c in done):
                    out.append({"claim": n, "tribodyn": f"not computed ({why})",
                                "paper": "", "tolerance": "", "pass": None})

    def known(values, what):
        """The values a claim compares; a failed point (NaN) makes the claim 'not computed', not failed."""
        if not np.all(np.isfinite(values)):
            raise NotComputed(f"{what}: a point did not converge or its solver failed")
        return values

    sw, h = data["sweeps"], data["histories"]

    def hist(key):
        """A coupled time history; one whose Eq. 12 loop did not converge decides no claim."""
        e = h[key]
        if not e.get("summary", {}).get("converged", True):
            raise NotComputed(f"{key}: the Eq. 12 loop did not converge")
        return e
    step = data.get("step_hz", 100.0)
    near = lambda f, f0: abs(f - f0) <= max(0.05 * f0, step)

    def smooth_sweep():
        sm = sw["0.0"]
        f1, a1 = _peak(sm["mesh_frequency_hz"], sm["dte_rms_m"], 1000, 2200)
        f2, a2 = _peak(sm["mesh_frequency_hz"], sm["dte_rms_m"], 2200, 3500)
        add("DTE rms peak near 1450 Hz (smooth)", f"{f1:.0f} Hz, {a1 * 1e6:.2f} um", "1450 Hz", "+-max(5%, one step)",
            near(f1, 1450))
        add("DTE rms peak near 3000 Hz (smooth)", f"{f2:.0f} Hz, {a2 * 1e6:.2f} um", "3000 Hz", "+-max(5%, one step)",
            near(f2, 3000))
        add("3000 Hz DTE peak larger than the 1450 Hz peak", f"{a2 / a1:.2f} (ratio 3000/1450)", "> 1", "ratio > 1",
            a2 > a1)
        fy1, _ = _peak(sm["mesh_frequency_hz"], sm["fby_rms_n"], 1000, 2200)
        fy2, _ = _peak(sm["mesh_frequency_hz"], sm["fby_rms_n"], 2200, 3500)
        add("Fby rms peaks at 1450 and 3000 Hz (smooth)", f"{fy1:.0f}, {fy2:.0f} Hz", "1450, 3000 Hz",
            "+-max(5%, one step)", near(fy1, 1450) and near(fy2, 3000))
        cl = max(float(np.nanmax(sw[k]["contact_loss"])) for k in sw)
        add("No apparent separation (contact loss) at 340 N m", f"max contact-loss fraction {cl:.2f}", "none", "== 0",
            cl == 0.0)

    section(smooth_sweep, list(SMOOTH_SWEEP_CLAIMS))

    def at(rows, key, f0=1700.0):
        """The converged value at the sweep frequency nearest f0 (NaN if that point did not converge)."""
        i = int(np.argmin(np.abs(np.asarray(rows["mesh_frequency_hz"]) - f0)))
        return float(_converged(rows, key)[i])

    def dte_overlap():
        sm = sw["0.0"]
        f_r = np.asarray(sw["0.66"]["mesh_frequency_hz"])
        d0 = np.array([at(sm, "dte_rms_m", f) for f in f_r])
        d2 = _converged(sw["0.66"], "dte_rms_m")
        rel = np.abs(d2 - d0) / np.maximum(d0, 1e-30)
        both = np.isfinite(rel)
        if both.sum() < 3:
            raise NotComputed("fewer than 3 frequencies converged for both smooth and Rq 0.66")
        spread = float(rel[both].max())
        add("Roughness curves of DTE rms nearly overlap",
            f"max rel. difference {spread:.1%} ({int(both.sum())} of {both.size} frequencies converged)",
            "nearly overlap", "< 10%", spread < 0.10)

    def rough_resonance():
        rows = sw["0.66"]
        f_r = np.asarray(rows["mesh_frequency_hz"])
        win = (f_r >= 1000) & (f_r <= 2600)
        fbx = _converged(rows, "fbx_rms_n")
        # a point of the window that did not converge may be the peak: no location then
        known(fbx[win], "Fbx of the Rq 0.66 sweep at 1000-2600 Hz")
        fpx, _ = _peak(f_r, fbx, 1000, 2600)
        add("Fbx rms primary resonance near 1700 Hz (Rq 0.66)", f"{fpx:.0f} Hz", "1700 Hz", "+-max(5%, one step)",
            near(fpx, 1700))

    def fbx_rises():
        v = known([at(sw[k], "fbx_rms_n") for k in ("0.0", "0.3", "0.66")], "Fbx at 1700 Hz")
        add("Fbx rms at 1700 Hz rises with roughness", " < ".join(f"{x:.1f}" for x in v) + " N",
            "smooth < 0.3 < 0.66", "strict order", v[0] < v[1] < v[2])

    section(dte_overlap, ["Roughness curves of DTE rms nearly overlap"])
    section(rough_resonance, ["Fbx rms primary resonance near 1700 Hz (Rq 0.66)"])
    section(fbx_rises, ["Fbx rms at 1700 Hz rises with roughness"])
    def smooth_fbx():
        fpx_s, _ = _peak(sw["0.0"]["mesh_frequency_hz"], sw["0.0"]["fbx_rms_n"], 1000, 2600)
        add("Fbx rms primary resonance near 1700 Hz (smooth)", f"{fpx_s:.0f} Hz", "1700 Hz", "+-max(5%, one step)",
            near(fpx_s, 1700))

    section(smooth_fbx, ["Fbx rms primary resonance near 1700 Hz (smooth)"])

    def temperatures():
        ts = data["temperature_sweeps"]
        vt = known([at(ts[k], "fbx_rms_n") for k in ("30.0", "60.0", "90.0")], "Fbx at 1700 Hz")
        add("Rq 0.3: Fbx rms at 1700 Hz lowest at 60 C of 30/60/90 C", ", ".join(f"{x:.1f}" for x in vt) + " N",
            "60 C lowest", "strict", vt[1] < vt[0] and vt[1] < vt[2])

    section(temperatures, ["Rq 0.3: Fbx rms at 1700 Hz lowest at 60 C of 30/60/90 C"])
    def cm_smooth():
        cm_s = max(hist("3000_0.0_90")["engagement_cm"])
        add("cm at 3000 Hz, smooth, peak about 100 N s/m", f"{cm_s:.1f} N s/m", "~100 N s/m", "factor 2",
            50 <= cm_s <= 200)

    section(cm_smooth, ["cm at 3000 Hz, smooth, peak about 100 N s/m"])

    def cm_shape(rq):
        def fn():
            e = hist(f"3000_{rq}_90")
            s = np.asarray(e["engagement_position"])
            cm = np.asarray(e["engagement_cm"])
            sp = float(s[int(np.argmax(cm))])
            ends = max(cm[0], cm[-1])
            add(f"cm at 3000 Hz (Rq {rq}) peaks near the pitch point, lowest at SAP and tip",
                f"peak at s = {sp:.2f} (pitch {e['pitch_position']:.2f}); ends/peak = {ends / cm.max():.2f}",
                "peak at pitch", "|s - s_pitch| <= 0.25 and ends < 50% of peak",
                abs(sp - e["pitch_position"]) <= 0.25 and ends < 0.5 * cm.max())
        return fn

    section(cm_shape("0.0"), ["cm at 3000 Hz (smooth) peaks near the pitch point"])
    def cm_temperature():
        cm_s = max(hist("3000_0.0_90")["engagement_cm"])
        c60_s = max(hist("3000_0.0_60")["engagement_cm"])
        add("cm at 90 C below cm at 60 C (3000 Hz, smooth)", f"{cm_s:.1f} vs {c60_s:.1f} N s/m", "90 C < 60 C",
            "strict", cm_s < c60_s)

    section(cm_temperature, ["cm at 90 C below cm at 60 C (3000 Hz, smooth)"])

    def fs_fr(key):
        def fn():
            e = hist(key)
            s = np.asarray(e["engagement_position"])
            fs = np.asarray(e["engagement_fs"])
            fr = np.asarray(e["engagement_fr"])
            before = np.median(fs[s < e["pitch_position"] - 0.1])
            after = np.median(fs[s > e["pitch_position"] + 0.1])
            add(f"Fs reverses across the pitch point ({key})", f"median before {before:.2f} N, after {after:.2f} N",
                "opposite signs", "sign change", before * after < 0)
            frac, robust, n_out = fr_fs_ratios(s, fs, fr, e.get("contact_ratio"))
            add(f"|Fr| << |Fs| ({key})",
                f"max|Fr|/max|Fs| = {frac:.3f} (as the paper reads it; without the load-transfer samples, "
                f"{n_out} within +-{LOAD_TRANSFER_WINDOW:g} of s = eps - 1 and 1: {robust:.3f})",
                "<< 1", "< 0.2 on the plain ratio", frac < 0.2)
        return fn

    section(fs_fr("3000_0.0_90"), ["Fs reverses across the pitch point (smooth)", "|Fr| << |Fs| (smooth)"])
    fsmax = {k: max(abs(x) for x in np.asarray(h[k]["engagement_fs"]).ravel()) for k in h}

    def fs_frequency():
        hist("2150_0.0_90"), hist("3000_0.0_90")
        add("Fs largest at 3000 Hz, smaller at 2150 Hz (smooth)",
            f"{fsmax['2150_0.0_90']:.2f} (2150) vs {fsmax['3000_0.0_90']:.2f} N (3000)", "3000 > 2150", "strict",
            fsmax["3000_0.0_90"] > fsmax["2150_0.0_90"])

    section(fs_frequency, ["Fs largest at 3000 Hz, smaller at 2150 Hz (smooth)"])

    def rough_histories():
        cm_r = max(hist("3000_0.66_90")["engagement_cm"])
        add("cm at 3000 Hz, Rq 0.66, peak about 3000 N s/m", f"{cm_r:.0f} N s/m", "~3000 N s/m", "factor 2",
            1500 <= cm_r <= 6000)
        cm_shape("0.66")()
        c60 = max(hist("3000_0.66_60")["engagement_cm"])
        add("cm at 90 C below cm at 60 C (3000 Hz, Rq 0.66)", f"{cm_r:.0f} < {c60:.0f} N s/m", "90 C < 60 C",
            "strict", cm_r < c60)
        fs_fr("3000_0.66_90")()
        add("Fs grows with roughness (3000 Hz)", f"{fsmax['3000_0.0_90']:.1f} -> {fsmax['3000_0.66_90']:.1f} N",
            "rough > smooth", "strict", fsmax["3000_0.66_90"] > fsmax["3000_0.0_90"])

    section(rough_histories, ["cm at 3000 Hz, Rq 0.66, peak about 3000 N s/m", "cm shape at Rq 0.66",
                              "cm at 90 C below 60 C (Rq 0.66)", "Fs and Fr at Rq 0.66", "Fs grows with roughness"])
    return out


# ----------------------------------------------------------------------------- figures

def figures(data: dict, out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    styles = {k: v for k, v in {"0.0": ("-", "smooth"), "0.3": ("--", "Rq 0.3 um"), "0.66": (":", "Rq 0.66 um")}.items()
              if k in data["sweeps"]}
    h = data["histories"]
    hist_rq = [rq for rq in ("0.0", "0.66") if f"3000_{rq}_90" in h]

    def save(fig, name):
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)

    def curve(a, s, key, fmt, scale=1.0, **kw):
        """Converged points joined; points that did not converge as crosses (not joined)."""
        f = np.asarray(s["mesh_frequency_hz"])
        v = np.asarray(s[key], float) * scale
        ok = np.asarray(s["converged"], float) > 0
        line, = a.plot(f, np.where(ok, v, np.nan), fmt, ms=3, **kw)
        if (~ok & np.isfinite(v)).any():
            a.plot(f[~ok], v[~ok], "x", color=line.get_color(), ms=6, label="not converged")

    fig, ax = plt.subplots(2, 1, figsize=(7, 7), sharex=True)
    for k, (ls, lab) in styles.items():
        s = data["sweeps"][k]
        curve(ax[0], s, "dte_rms_m", "o" + ls, 1e6, label=lab)
        curve(ax[1], s, "fby_rms_n", "o" + ls, 1e-3, label=lab)
    ax[0].set_ylabel("(eps_d)rms [um]"); ax[1].set_ylabel("(Fby)rms [kN]"); ax[1].set_xlabel("fm [Hz]")
    ax[0].legend(); ax[0].set_title("Fig. 5: roughness, 90 C, 340 N m")
    save(fig, "fig05_dte_fby_vs_fm.png")

    fig, ax = plt.subplots(figsize=(7, 4))
    for k, (ls, lab) in styles.items():
        s = data["sweeps"][k]
        curve(ax, s, "fbx_rms_n", "o" + ls, label=lab)
    ax.set_xlabel("fm [Hz]"); ax.set_ylabel("(Fbx)rms [N]"); ax.legend(); ax.set_title("Fig. 10: Fbx vs roughness, 90 C")
    save(fig, "fig10_fbx_vs_fm.png")

    if data["temperature_sweeps"]:
        fig, ax = plt.subplots(figsize=(7, 4))
        for k in ("30.0", "60.0", "90.0"):
            s = data["temperature_sweeps"][k]
            curve(ax, s, "fbx_rms_n", "o-", label=f"{float(k):g} C")
        ax.set_xlabel("fm [Hz]"); ax.set_ylabel("(Fbx)rms [N]"); ax.legend()
        ax.set_title("Fig. 11: Fbx vs inlet temperature, Rq 0.3 um")
        save(fig, "fig11_fbx_temperature.png")

    for name, key, ylab, title in (("fig06_fs.png", "fs", "Fs [N]", "Fig. 6: sliding friction per pair"),
                                   ("fig07_fr.png", "fr", "Fr [N]", "Fig. 7: rolling friction per pair"),
                                   ("fig09_cm.png", "cm", "cm [N s/m]", "Fig. 9: mesh damping per pair")):
        fig, ax = plt.subplots(len(hist_rq), 3, figsize=(11, 3 * len(hist_rq)), sharex=True, squeeze=False)
        for i, rq in enumerate(hist_rq):
            for j, f in enumerate(HISTORY_FREQS):
                e = h.get(f"{f:g}_{rq}_90")
                if e is None:      # not in the plan, or its solver failed (listed in the report)
                    ax[i, j].text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax[i, j].transAxes)
                    continue
                tau = np.asarray(e["tau"])
                arr = np.asarray(e[key])
                for n in range(arr.shape[0]):
                    ax[i, j].plot(tau, arr[n], lw=1, label=f"pair {n + 1}")
                ax[i, j].plot(tau, arr.sum(0), "k-", lw=1.5, label="sum")
                ax[i, j].set_title(f"{f:g} Hz, {'smooth' if rq == '0.0' else 'Rq 0.66 um'}", fontsize=9)
                ax[i, j].set_ylabel(ylab)
        for j in range(3):
            ax[-1, j].set_xlabel("mesh cycle t/Tm")
        ax[0, 0].legend(fontsize=7); fig.suptitle(title)
        save(fig, name)

    fig, ax = plt.subplots(1, 3, figsize=(11, 3.5))
    for j, f in enumerate(HISTORY_FREQS):
        e = h.get(f"{f:g}_{hist_rq[-1]}_90")
        if e is None:
            ax[j].text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax[j].transAxes)
            continue
        fs, fr, r1, r2 = (np.asarray(e[k]) for k in ("fs", "fr", "r1", "r2"))
        ax[j].plot(e["tau"], ((fs - fr) * r1).sum(0), "-", label="sum (Fs-Fr) R1")
        ax[j].plot(e["tau"], ((fs + fr) * r2).sum(0), ":", label="sum (Fs+Fr) R2")
        ax[j].set_title(f"{f:g} Hz, Rq {hist_rq[-1]} um", fontsize=9); ax[j].set_xlabel("t/Tm"); ax[j].set_ylabel("N m")
    ax[0].legend(fontsize=7); fig.suptitle("Fig. 8: friction moments")
    save(fig, "fig08_moments.png")

    fig, ax = plt.subplots(1, len(hist_rq), figsize=(5 * len(hist_rq), 3.5), squeeze=False)
    ax = ax[0]
    for i, rq in enumerate(hist_rq):
        for t_c in TEMPERATURES:
            e = h.get(f"3000_{rq}_{t_c:g}")
            if e is None:       # that point's solver failed: listed in the report
                continue
            ax[i].plot(e["engagement_position"], e["engagement_cm"], label=f"{t_c:g} C")
        ax[i].axvline(h[f"3000_{rq}_90"]["pitch_position"], color="grey", lw=0.8)
        ax[i].set_title(f"cm along the engagement, 3000 Hz, {'smooth' if rq == '0.0' else 'Rq 0.66 um'}", fontsize=9)
        ax[i].set_xlabel("engagement position s [mesh periods from SAP]"); ax[i].set_ylabel("cm [N s/m]")
    ax[0].legend(); save(fig, "fig12_cm_temperature.png")

    conv = convergence_table(data)
    if conv:
        fig, ax = plt.subplots(1, 3, figsize=(11, 3.5))
        for point, rows in conv.items():
            dx = [r["dx_m"] * 1e6 for r in rows]
            for a, key in zip(ax, ("fs_max_n", "cm_max_ns_per_m", "fbx_rms_n")):
                a.plot(dx, [r[key] for r in rows], "o-", label=point)
        for a, lab in zip(ax, ("max |Fs| per pair [N]", "cm max [N s/m]", "(Fbx)rms [N]")):
            a.set_xlabel("EHL cell dx [um]"); a.set_ylabel(lab); a.invert_xaxis()
        ax[0].legend(fontsize=7); fig.suptitle("Rough friction against the EHL grid (Eq. 12 converged points)")
        save(fig, "fig13_rough_convergence.png")
    return paths


def refinement(data: dict, f, rq, t_c=90.0) -> list[dict]:
    """One grid-convergence point's rows by decreasing dx (empty if the plan did not compute it)."""
    rows = (data.get("convergence") or {}).get("rows", {})
    return sorted((r for k, r in rows.items() if k.startswith(f"{float(f):g}_{rq}_{float(t_c):g}_dx")),
                  key=lambda r: -r["dx_m"])


def last_change(rows: list[dict], key: str) -> float:
    """The relative change of rows' `key` over the last refinement, relative to the finest."""
    a, b = rows[-2][key], rows[-1][key]
    return abs(b - a) / max(abs(b), 1e-30)


def convergence_table(data: dict) -> dict:
    """{"<fm> Hz, Rq <Rq> um, <T> C": [rows by decreasing dx]} of the grid-convergence points."""
    out = {}
    for f, rq, t_c in (data.get("convergence") or {}).get("points", []):
        rows = refinement(data, f, rq, t_c)
        if rows:
            out[f"{f:g} Hz, Rq {rq} um, {t_c:g} C"] = rows
    return out


def convergence_markdown(data: dict) -> list[str]:
    conv = convergence_table(data)
    if not conv:
        return []
    lines = ["## Rough friction against the EHL grid", "",
             "The rough claims above (Fbx rising with roughness, the 60 C minimum, cm at Rq 0.66 um, Fs growing with "
             "roughness) rest on rough friction, which converges slowly with the EHL cell dx. The same coupled points "
             "at each dx (fig13):", "",
             "| point | dx [um] | N | max\\|Fs\\| [N] | cm max [N s/m] | (Fbx)rms [N] | Eq. 12 converged |",
             "|---|---|---|---|---|---|---|"]
    for point, rows in conv.items():
        for r in rows:
            lines.append(f"| {point} | {r['dx_m'] * 1e6:g} | {r['grid_points']} | {r['fs_max_n']:.3g} | "
                         f"{r['cm_max_ns_per_m']:.4g} | {r['fbx_rms_n']:.4g} | {'yes' if r['converged'] else 'no'} |")
        if len(rows) >= 2:
            ch = {k: last_change(rows, k) for k in ("fs_max_n", "cm_max_ns_per_m", "fbx_rms_n")}
            lines.append(f"| {point}: change over the last refinement | | | {ch['fs_max_n']:.1%} | "
                         f"{ch['cm_max_ns_per_m']:.1%} | {ch['fbx_rms_n']:.1%} | |")
    return lines + [""]


def _inputs_line(data: dict) -> str:
    model = data.get("overrides", {}).get("lubricant.pressure_viscosity", "ester_correlation")
    if model == "calibrated_cm100":
        return ("Inputs: the paper's example (Tables 1-2, 340 N m), DESIGN §1 defaults for everything the paper does "
                "not print, except alpha: the calibrated_cm100 preset (the ester correlation times a factor identified "
                "from the paper's smooth cm of 100 N s/m at 3000 Hz, 90 C). That claim is the calibration; every other "
                "claim is validation.")
    return ("Inputs: the paper's example (Tables 1-2, 340 N m), DESIGN §1 defaults for everything the paper does not "
            "print (alpha: the ester correlation, 5.14 GPa^-1 at 90 C; no published value for this oil class could be "
            "read, core/lubricant.py). Nothing was tuned to agree.")


def markdown(data: dict, rows: list[dict], figs: list[Path], cmd: str, sensitivity: dict | None = None) -> str:
    lines = ["# tribodyn vs Li & Kahraman (2013): reproduction report", "",
             f"Generated by `{cmd}` ({data['plan']}). " + _inputs_line(data), "",
             "| claim (DESIGN §2) | tribodyn | paper | tolerance | result |", "|---|---|---|---|---|"]
    cell = lambda x: str(x).replace("|", "\\|")  # noqa: E731  (a | inside a cell would end it)
    for r in rows:
        verdict = "not computed" if r["pass"] is None else ("pass" if r["pass"] else "**fail**")
        lines.append(f"| {cell(r['claim'])} | {cell(r['tribodyn'])} | {cell(r['paper'])} | {cell(r['tolerance'])} "
                     f"| {verdict} |")
    lines += ["", "Peaks are read on the sweep's own grid: a 100 Hz grid can step over narrow jump regions. The "
              "uncoupled 10 Hz sweeps up and down (docs/results/README.md) resolve the first peak at 1430 Hz "
              "(26.2 um, with separation), larger than the 3000 Hz one."]
    n_pass = sum(r["pass"] is True for r in rows)
    n_done = sum(r["pass"] is not None for r in rows)
    lines += ["", f"{n_pass} of {n_done} computed claims pass; {len(rows) - n_done} not computed.", ""]
    notes = [(r, text) for r in rows if r["pass"] is False
             for text in [disagreement(r["claim"], data)] if text is not None]
    if notes:
        lines += ["Where tribodyn disagrees with the paper, by how much, and what was checked:", ""]
        lines += [f"- {cell(r['claim'])}: tribodyn {cell(r['tribodyn'])} against the paper's {cell(r['paper'])}. "
                  f"{text}" for r, text in notes] + [""]
    n_pts = sum(len(s["converged"]) for s in data["sweeps"].values())
    n_conv = sum(sum(bool(c) for c in s["converged"]) for s in data["sweeps"].values())
    lines += [f"Sweep points converged (Eq. 12 < 1e-5): {n_conv} of {n_pts}.", ""]
    errs = dict(data.get("errors", {}))
    for key, s in data["sweeps"].items():
        for f, e in zip(s["mesh_frequency_hz"], s.get("error", [])):
            if e:
                errs[f"sweep Rq {key} um, {f:.0f} Hz"] = e
    if errs:
        lines += ["Points whose solver failed (left out of the claims above, which then read 'not computed'):", ""]
        lines += [f"- {k}: {v}" for k, v in errs.items()] + [""]
    if data.get("timing_s"):
        lines.append("Timing (wall; `total` is the last run's, which resumes an interrupted one's finished sweeps): "
                     + ", ".join(f"{k} {v:.0f} s" for k, v in data["timing_s"].items()) + ".")
        lines.append("")
    nc = [f"Rq {key} um {f:.0f} Hz ({int(it)} feedbacks, residual {res:.1e})"
          for key, s in data["sweeps"].items()
          for f, c, it, res, e in zip(s["mesh_frequency_hz"], s["converged"], s["iterations"], s["residual"],
                                      s.get("error", [""] * len(s["converged"]))) if not c and not e]
    if nc:
        lines += ["Sweep points that did not converge (their claims read 'not computed'): " + ", ".join(nc) + ".", ""]
    eff = []
    timing = data.get("timing_s", {})
    runs = [(f"Rq {key} um", s, timing.get(f"sweep_rq{key}")) for key, s in data["sweeps"].items()]
    runs += [(f"Rq 0.3 um {float(t):g} C", s, timing.get(f"sweep_rq0.3_{float(t):g}C"))
             for t, s in data.get("temperature_sweeps", {}).items() if float(t) != 90.0]
    for name, s, wall in runs:
        solved = ~np.asarray(s.get("cached", [False] * len(s["converged"])), bool)
        cpu = np.asarray(s.get("cpu_s", [np.nan] * solved.size), float)[solved]
        use_cpu = bool(np.isfinite(cpu).all())
        busy = np.nansum(cpu if use_cpu else np.asarray(s.get("elapsed_s", [np.nan] * solved.size), float)[solved])
        if busy > 0 and wall and data.get("workers"):
            from_cache = f", {int((~solved).sum())} read from the cache" if (~solved).any() else ""
            eff.append(f"{name} {busy:.0f} s of point solves ({'CPU' if use_cpu else 'wall, inflated on a shared machine'}"
                       f"{from_cache}) in {wall:.0f} s on {data['workers']} workers ({busy / (data['workers'] * wall):.0%})")
    if eff:
        lines += ["Parallel efficiency (sum of the points' solve times / (workers x sweep wall time)): "
                  + "; ".join(eff) + ".", ""]
    lines += convergence_markdown(data)
    lines += [f"![{p.stem}]({p.name})" for p in figs]
    text = "\n".join(lines) + "\n"
    if sensitivity is not None:
        from tribodyn.sensitivity import markdown_section
        text += "\n" + markdown_section(sensitivity)
    return text


def _executor(workers: int, scheduler: str | None):
    if scheduler:
        from tribodyn.core.study import dask_executor
        return dask_executor(scheduler)
    return default_executor(workers)


def run_report(out: Path, plan_name: str = "full", workers: int = 2, reuse: bool = True, log=sys.stderr,
               scheduler: str | None = None, grid: str = "plan", step_hz: float | None = None) -> Path:
    """Compute (or reload) the plan's data and write OUT/report.md with its figures. Finished points are
    kept under OUT/cache (one file each): a killed run resumes there; reuse=False clears it. The
    sensitivity plan writes OUT/sensitivity.json, which every report in OUT then includes."""
    out.mkdir(parents=True, exist_ok=True)
    cache_dir = out / "cache"
    if not reuse and cache_dir.is_dir():
        shutil.rmtree(cache_dir)
    cache = PointCache(cache_dir)
    cmd = f"tribodyn report --plan {plan_name} --out {out}" + (f" --grid {grid}" if grid != "plan" else "") \
        + (f" --step {step_hz:g}" if step_hz is not None else "")
    sens_path = out / "sensitivity.json"
    data_path = out / "data.json"
    if plan_name == "sensitivity":
        from tribodyn import sensitivity
        if reuse and sens_path.is_file():
            log.write(f"reusing {sens_path} (delete it to recompute)\n")
        else:
            ex = _executor(workers, scheduler)
            try:
                sens = sensitivity.compute(ex, log, cache, grid=grid)
            finally:
                ex.shutdown()
            sens["command"] = cmd
            sens_path.write_text(json.dumps(sens))
        if not data_path.is_file():
            md = out / "sensitivity.md"
            md.write_text("# tribodyn vs Li & Kahraman (2013): sensitivity\n\n"
                          + sensitivity.markdown_section(json.loads(sens_path.read_text())))
            return md
    elif reuse and data_path.is_file():
        log.write(f"reusing {data_path} (delete it to recompute)\n")
    else:
        plan = plan_variant(PLANS[plan_name], grid, step_hz)
        t0 = time.time()
        partial = out / "data.partial.json"
        before = json.loads(partial.read_text()) if reuse and partial.is_file() else None
        ex = _executor(workers, scheduler)
        try:
            data = compute(plan, workers, log, lambda d: partial.write_text(json.dumps(d)), before, executor=ex,
                           cache=cache)
        finally:
            ex.shutdown()
        data["step_hz"] = plan.step_hz
        data["command"] = cmd
        data["timing_s"]["total"] = time.time() - t0
        if scheduler:
            data["scheduler"] = scheduler
        data_path.write_text(json.dumps(data))
        partial.unlink(missing_ok=True)
    data = json.loads(data_path.read_text())
    sens = json.loads(sens_path.read_text()) if sens_path.is_file() else None
    rows = claims(data)
    figs = figures(data, out)
    md = out / "report.md"
    md.write_text(markdown(data, rows, figs, data.get("command", cmd), sens))
    return md
