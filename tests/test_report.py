"""The reproduction report's claim checks: real numbers decide pass/fail; missing data is
'not computed', never a pass."""
import numpy as np

from tribodyn.report import claims, markdown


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
