"""The reproduction report's claim checks: real numbers decide pass/fail; missing data is
'not computed', never a pass."""
import numpy as np
import pytest

from tribodyn.core.config import load_config
from tribodyn.report import PLANS, claims, history_jobs, markdown


def _sweep(f, dte, fbx, loss=0.0):
    n = len(f)
    return {"mesh_frequency_hz": list(f), "dte_rms_m": list(dte), "fby_rms_n": list(np.asarray(dte) * 1e9),
            "fbx_rms_n": list(fbx), "contact_loss": [loss] * n, "converged": [1.0] * n, "iterations": [2.0] * n,
            "residual": [1e-7] * n, "cm_max_ns_per_m": [1.0] * n, "error": [""] * n}


def _hist(cm_peak_at, fs_sign_change=True):
    s = np.linspace(0, 1.75, 50)
    cm = np.exp(-((s - cm_peak_at) / 0.2) ** 2) * 100
    fs = np.where(s < 0.877, 10.0, -10.0) if fs_sign_change else np.full_like(s, 10.0)
    return {"engagement_position": s.tolist(), "engagement_cm": cm.tolist(), "engagement_fs": fs.tolist(),
            "engagement_fr": (0.1 * fs).tolist(), "pitch_position": 0.877}


def _data(peaks=(1450, 3000), big=3000):
    f = np.arange(500, 3501, 100.0)
    dte = 1e-6 + sum((3e-6 if p == big else 2e-6) * np.exp(-((f - p) / 60) ** 2) for p in peaks)
    fbx = 1 + 10 * np.exp(-((f - 1700) / 80) ** 2)
    h = {f"{fr:g}_0.0_{t}": _hist(0.877) for fr in (1450, 2150, 3000) for t in ("90",)}
    h["3000_0.0_60"] = {**_hist(0.877), "engagement_cm": (np.array(_hist(0.877)["engagement_cm"]) * 2).tolist()}
    h["2150_0.0_90"]["engagement_fs"] = (np.array(h["2150_0.0_90"]["engagement_fs"]) * 0.5).tolist()
    return {"plan": "synthetic", "sweeps": {"0.0": _sweep(f, dte, fbx)}, "histories": h,
            "temperature_sweeps": {}, "step_hz": 100.0}


def _by_name(rows):
    return {r["claim"]: r for r in rows}


def test_claims_pass_and_fail_on_the_numbers():
    rows = _by_name(claims(_data()))
    assert rows["DTE rms peak near 1450 Hz (smooth)"]["pass"] is True
    assert rows["3000 Hz DTE peak larger than the 1450 Hz peak"]["pass"] is True
    assert rows["cm at 3000 Hz, smooth, peak about 100 N s/m"]["pass"] is True
    rows = _by_name(claims(_data(peaks=(1200, 3000), big=1200)))
    assert rows["DTE rms peak near 1450 Hz (smooth)"]["pass"] is False
    assert rows["3000 Hz DTE peak larger than the 1450 Hz peak"]["pass"] is False


def test_missing_surfaces_are_not_computed_never_passed():
    rows = claims(_data())
    missing = [r for r in rows if r["pass"] is None]
    assert missing and all("not computed" in r["tribodyn"] for r in missing)
    md = markdown(_data(), rows, [], "test")
    assert "not computed" in md and f"{len(missing)} not computed" in md


def test_rough_sweeps_on_fewer_frequencies_are_compared_at_the_same_frequency():
    data = _data()
    f = np.arange(1100, 3501, 300.0)             # the rough plan's sweeps: from 1100 Hz, 300 Hz steps
    fbx_s = data["sweeps"]["0.0"]
    base = lambda ff: 1 + 10 * np.exp(-((ff - 1700) / 80) ** 2)  # noqa: E731
    data["sweeps"]["0.3"] = _sweep(f, 1e-6 + 0 * f, 2 * base(f))
    data["sweeps"]["0.66"] = _sweep(f, 1e-6 + 0 * f, 3 * base(f))
    rows = _by_name(claims(data))
    r = rows["Fbx rms at 1700 Hz rises with roughness"]
    # the smooth value is read at 1700 Hz of its own (100 Hz) sweep, the rough ones at theirs
    assert r["pass"] is True and r["tribodyn"].startswith(f"{np.interp(1700, fbx_s['mesh_frequency_hz'], fbx_s['fbx_rms_n']):.1f}")
    assert rows["Fbx rms primary resonance near 1700 Hz (Rq 0.66)"]["pass"] is True
    # a rough point that did not converge is 'not computed', not a failed claim
    data["sweeps"]["0.66"]["converged"][2] = 0.0           # 1700 Hz
    all_rows = claims(data)
    rows = _by_name(all_rows)
    assert rows["Fbx rms at 1700 Hz rises with roughness"]["pass"] is None
    # nor is the resonance located among the others (the missing point may be the peak)
    assert rows["Fbx rms primary resonance near 1700 Hz (Rq 0.66)"]["pass"] is None
    # the DTE overlap still reads the converged frequencies; every claim appears once
    assert rows["Roughness curves of DTE rms nearly overlap"]["pass"] is not None
    names = [r["claim"] for r in all_rows]
    assert len(names) == len(set(names))


def test_an_interrupted_report_reuses_only_matching_sweeps():
    from tribodyn.report import PLANS, _reusable
    plan = PLANS["rough"]
    rows = _sweep(np.arange(500, 3501, 300.0), np.ones(11), np.ones(11))
    partial = {"overrides": dict(plan.overrides), "sweeps": {"0.3": rows}}
    need = np.arange(1100, 3501, 300.0)
    assert _reusable(partial, plan, "sweeps", "0.3", need) is rows          # a superset of the frequencies
    assert _reusable(partial, plan, "sweeps", "0.66", need) is None         # not computed yet
    assert _reusable(partial, plan, "sweeps", "0.3", np.array([1000.0])) is None
    other = {**partial, "overrides": {**plan.overrides, "ehl.grid_points": 256}}
    assert _reusable(other, plan, "sweeps", "0.3", need) is None            # other settings: never reused


def test_a_smooth_only_plan_computes_no_rough_time_history():
    # the smooth plan (paper resolution) once also solved the Rq 0.66 um histories there: five rough
    # points of about 10 min each in a plan meant to take minutes
    smooth = history_jobs(PLANS["smooth"], load_config(None, PLANS["smooth"].overrides))
    assert sorted(smooth) == ["1450_0.0_90", "2150_0.0_90", "3000_0.0_30", "3000_0.0_60", "3000_0.0_90"]
    assert all(c.roughness.rq_m == 0 for c in smooth.values())
    rough = history_jobs(PLANS["rough"], load_config(None, PLANS["rough"].overrides))
    assert {"3000_0.66_90", "3000_0.66_30", "3000_0.66_60"} <= set(rough)
    assert rough["3000_0.66_90"].roughness.rq_m == 0.66e-6 and rough["3000_0.66_90"].ehl.rough_cells_per_step == 1.0


def test_fr_fs_claim_reads_the_plain_ratio_and_shows_the_one_without_the_load_transfer_spike():
    from tribodyn.report import LOAD_TRANSFER_WINDOW, fr_fs_ratios
    data = _data()
    e = data["histories"]["3000_0.0_90"]
    s = np.asarray(e["engagement_position"])
    e["contact_ratio"] = 1.7547
    fr = np.full_like(s, 1.0)                       # |Fr| 1 N against |Fs| 10 N: 0.1
    spike = int(np.argmin(np.abs(s - 0.7547)))      # one sample at the double -> single transfer
    fr[spike] = 8.0
    e["engagement_fr"] = fr.tolist()
    plain, robust, n_out = fr_fs_ratios(s, e["engagement_fs"], fr, 1.7547)
    assert plain == 0.8 and robust == 0.1 and n_out >= 1
    row = _by_name(claims(data))["|Fr| << |Fs| (3000_0.0_90)"]
    assert row["pass"] is False                     # pass/fail on the plain reading, spike and all
    assert "0.800" in row["tribodyn"] and "0.100" in row["tribodyn"]
    fr[spike] = 1.0
    e["engagement_fr"] = fr.tolist()
    assert _by_name(claims(data))["|Fr| << |Fs| (3000_0.0_90)"]["pass"] is True
    # a sample farther from the transfers than the window is not left out
    far = int(np.argmin(np.abs(s - (0.7547 + 3 * LOAD_TRANSFER_WINDOW))))
    fr[far] = 8.0
    assert fr_fs_ratios(s, e["engagement_fs"], fr, 1.7547)[1] == 0.8


def test_missing_smooth_histories_are_not_computed_not_a_crash():
    data = _data()
    data["histories"] = {}
    rows = _by_name(claims(data))
    assert rows["cm at 3000 Hz, smooth, peak about 100 N s/m"]["pass"] is None
    assert rows["DTE rms peak near 1450 Hz (smooth)"]["pass"] is True
    data = _data()
    data["sweeps"] = {}
    rows = _by_name(claims(data))
    assert rows["DTE rms peak near 1450 Hz (smooth)"]["pass"] is None
    assert rows["cm at 3000 Hz, smooth, peak about 100 N s/m"]["pass"] is True


def test_grid_convergence_table_and_the_full_plan_jobs():
    from tribodyn.report import CONVERGENCE_DX_M, convergence_jobs, convergence_markdown, plan_variant
    plan = PLANS["full"]
    jobs = convergence_jobs(plan, load_config(None, plan.overrides))
    assert len(plan.convergence_points) >= 3 and set(CONVERGENCE_DX_M) == {1e-6, 0.5e-6, 0.35e-6}
    assert len(jobs) == len(plan.convergence_points) * 3
    assert {c.ehl.max_dx_m for c in jobs.values()} == set(CONVERGENCE_DX_M)
    assert all(c.roughness.rq_m > 0 for c in jobs.values())
    small = plan_variant(plan, "reduced", 1500.0)
    assert small.step_hz == 1500.0 and small.overrides["ehl.grid_points"] == 128
    # the 30 / 60 C sweeps: 200 Hz steps that hold 1700 Hz, where their claim is read; --step sets every sweep
    from tribodyn.report import temperature_frequencies
    f_t = temperature_frequencies(plan)
    assert f_t[0] == 500.0 and f_t[-1] == 3500.0 and np.allclose(np.diff(f_t), 200.0) and 1700.0 in f_t
    assert np.allclose(np.diff(temperature_frequencies(small)), 1500.0)
    assert np.allclose(sorted(small.convergence_dx_m), [2.8e-6, 4e-6, 8e-6])
    rows = {f"1700_0.66_90_dx{dx * 1e6:g}": {"dx_m": dx, "grid_points": int(1e-3 / dx), "fs_max_n": fs,
                                             "cm_max_ns_per_m": 100.0, "fbx_rms_n": 10.0, "converged": True}
            for dx, fs in ((1e-6, 4.0), (0.5e-6, 2.0), (0.35e-6, 1.9))}
    md = "\n".join(convergence_markdown({"convergence": {"points": [[1700.0, 0.66, 90.0]], "rows": rows}}))
    assert "| 1700 Hz, Rq 0.66 um, 90 C | 0.35 |" in md
    assert "5.3%" in md            # Fs 2.0 -> 1.9 over the last refinement, relative to the finest


def test_sensitivity_variations_change_only_their_input_and_keep_the_temperature_trend():
    import math
    from tribodyn.sensitivity import REDUCED_GRID, jobs, variations
    base = load_config()
    vs = variations(base)
    by = {(v.name, v.label): v for v in vs}
    sine = by[("Table 2 convention", "sin(q wm t + phi_q)")].config(base, 90.0)
    assert sine.excitation.phi_rad[0] == pytest.approx(base.excitation.phi_rad[0] - math.pi / 2, abs=1e-6)
    assert sine.supports == base.supports and sine.lubricant == base.lubricant
    a10 = by[("alpha", "10 GPa^-1 at 90 C")]
    s90, s60 = a10.config(base, 90.0).lubricant_state(), a10.config(base, 60.0).lubricant_state()
    d90, d60 = base.lubricant.at(90.0), base.lubricant.at(60.0)
    assert s90.alpha_per_pa == pytest.approx(10e-9)
    assert s60.alpha_per_pa / s90.alpha_per_pa == pytest.approx(d60.alpha_per_pa / d90.alpha_per_pa)
    assert s60.eta0_pa_s == d60.eta0_pa_s and a10.config(base, 60.0).operating.temperature_c == 60.0
    mu = by[("mu_b", "0.05")]
    todo = [j for j in jobs(vs) if vs[j[0]] is mu]
    assert len(todo) == 3 and all(j[3].lubricant.boundary_friction == 0.05 for j in todo)
    assert {j[3].operating.temperature_c for j in todo} == {30.0, 60.0, 90.0}
    assert all(j[3].roughness.rq_m == 0.3e-6 and j[3].ehl.grid_points == REDUCED_GRID["ehl.grid_points"]
               for j in todo)
    n_lub = sum(v.group == "lubricant" for v in vs)
    assert sum(1 for j in jobs(vs) if j[1] == "history") == 3 * n_lub


def _sens(results):
    """A sensitivity data set: lubricant variations with the given histories, no other group."""
    import dataclasses
    from tribodyn.sensitivity import Variation
    vs = [Variation("lubricant", "defaults", "-", "-"), Variation("lubricant", "alpha", "10", "range")]
    return {"variations": [dataclasses.asdict(v) for v in vs], "points": 6, "timing_s": {"total": 1.0},
            "grids": {"lubricant": "g1", "boundary": "g2", "dynamics": "g3"},
            "results": [{"histories": h, "rough": {}, "errors": {}} for h in results]}


def test_sensitivity_section_names_robust_claims_and_the_input_a_claim_hinges_on():
    from tribodyn.sensitivity import markdown_section, summarize
    h = _data()["histories"]
    low = {k: dict(v, engagement_cm=(np.asarray(v["engagement_cm"]) * 0.04).tolist()) for k, v in h.items()}
    data = _sens([low, h])                       # cm peak 4 N s/m at the defaults, 100 with alpha 10
    summ = summarize(data)
    cm = summ["cm at 3000 Hz, smooth, peak about 100 N s/m"]
    assert cm["failed"] == ["defaults"] and cm["held"] == ["alpha 10"]
    assert summ["Fs reverses across the pitch point (3000_0.0_90)"]["failed"] == []
    md = markdown_section(data)
    assert md.startswith("## Sensitivity")
    line = next(x for x in md.splitlines() if x.startswith("| cm at 3000 Hz, smooth, peak about 100"))
    assert "hinges on alpha" in line
    assert "robust: holds (2 of 2)" in next(x for x in md.splitlines() if x.startswith("| Fs reverses"))
    md_report = markdown(_data(), claims(_data()), [], "test", data)
    assert "## Sensitivity" in md_report


def test_sensitivity_compute_solves_each_group_once_and_resumes_from_its_cache(tmp_path, monkeypatch):
    # the real path on the reduced grid, two variations: the lubricant defaults (3 smooth coupled
    # points) and the dynamics defaults (uncoupled sweeps up and down, 500 Hz steps here)
    import io
    from tribodyn import sensitivity
    from tribodyn.core.study import PointCache, default_executor
    vs = [v for v in sensitivity.variations() if v.name == "defaults" and v.group in ("lubricant", "dynamics")]
    monkeypatch.setattr(sensitivity, "variations", lambda base=None: vs)
    monkeypatch.setattr(sensitivity, "DYNAMICS_STEP_HZ", 500.0)
    cache = PointCache(tmp_path / "cache")
    with default_executor(2) as pool:
        data = sensitivity.compute(pool, io.StringIO(), cache, grid="reduced")

        class Refuse:
            def submit(self, *a, **k):
                raise AssertionError("solved again")
        again = sensitivity.compute(Refuse(), io.StringIO(), cache, grid="reduced")
    assert data["points"] == 3 and len(list((tmp_path / "cache").glob("*.json"))) == 4
    assert again["results"] == json_roundtrip(data["results"])
    summ = sensitivity.summarize(data)
    cm = summ["cm at 3000 Hz, smooth, peak about 100 N s/m"]
    assert cm["failed"] == ["defaults"]                  # 3.8 N s/m on this grid, as in the smooth report
    loss = summ["No apparent separation (contact loss) at 340 N m [up]"]
    assert loss["held"] + loss["failed"] == ["defaults"]
    assert "reduced grid" in sensitivity.markdown_section(data)


def json_roundtrip(x):
    import json
    return json.loads(json.dumps(x))


def test_parallel_efficiency_leaves_out_the_points_read_from_the_cache():
    # a resumed sweep: its wall time covers only the points solved in this run
    data = _data()
    s = data["sweeps"]["0.0"]
    n = len(s["converged"])
    s["cpu_s"] = [100.0] * n
    s["cached"] = [True] * 11 + [False] * (n - 11)
    data.update(workers=2, timing_s={"sweep_rq0.0": 1000.0})
    md = markdown(data, claims(data), [], "test")
    # 20 solved points x 100 s over 2 workers x 1000 s: 100 %, not the 155 % all 31 would give
    assert "2000 s of point solves (CPU, 11 read from the cache) in 1000 s on 2 workers (100%)" in md


def test_what_was_checked_behind_a_failed_claim_quotes_the_reports_own_numbers():
    from tribodyn.report import DISAGREEMENTS, disagreement
    # without the data behind them the sentences are left out, never a placeholder or a stale number
    for prefix in DISAGREEMENTS:
        text = disagreement(prefix, {})
        assert text and "{" not in text and "}" not in text, prefix
    data = _data()
    data["histories"]["3000_0.66_90"] = {**_hist(0.877), "engagement_cm": (np.array(_hist(0.877)["engagement_cm"])
                                                                            * 25).tolist()}
    rows = {f"{f}_{rq}_90_dx{dx * 1e6:g}": {"dx_m": dx, "grid_points": 1000, "fs_max_n": fs, "cm_max_ns_per_m": 10.0,
                                           "fbx_rms_n": fbx, "converged": True}
            for f, rq in (("1700", "0.3"), ("1700", "0.66"), ("3000", "0.66"))
            for dx, fs, fbx in ((1e-6, 8.0, 12.0), (0.5e-6, 4.0, 9.0), (0.35e-6, 2.0, 6.5))}
    data["convergence"] = {"points": [], "rows": rows}
    # the rough peak cm 25x the smooth one; the finest rows' Fbx against the smooth sweep's at 1700 Hz (11 N)
    cm = disagreement("cm at 3000 Hz, Rq 0.66, peak about 3000 N s/m", data)
    assert "25x over the smooth one" in cm and "2484 against 99.4 N s/m" in cm   # the sampled peak, 99.37
    fbx = disagreement("Fbx rms at 1700 Hz rises with roughness", data)
    assert "at dx 0.35 um Fbx rms is 6.5 N (Rq 0.3) and 6.5 N (Rq 0.66) against 11.0 N smooth" in fbx
    assert "below the smooth one" in fbx and "100% (Rq 0.3)" in fbx and "at Rq 0.3 um and 0.66 um the peak" in fbx
    fr = disagreement("|Fr| << |Fs| (3000_0.66_90)", data)
    assert "rough max|Fr| is 1.0 N" in fr and "falls to 2 N at dx 0.35 um" in fr
    from tribodyn.report import FR_ROUGH_DX05_N
    assert f"ratio is {FR_ROUGH_DX05_N / 4.0:.1f}" in fr           # the measured Fr over the dx 0.5 um row's Fs
    assert "one-sample Fr spike" in disagreement("|Fr| << |Fs| (3000_0.0_90)", data)
