"""Soak, bounded: 10^6 samples per channel (5 channels) through the sensor publisher and the
recorder with stream_reliability:=reliable: none lost, none duplicated, in order, and the RSS of
both processes does not grow with the stream (printed; the long run is `python -m bench soak`).
About 20 s of sim time at 51.2 kS/s, paced at real-time factor 4 (~5 s of streaming)."""
from __future__ import annotations

import json

import pytest

from ros_support import PY, require_netns, ros_env, run

pytestmark = pytest.mark.ros

SAMPLES = 1_000_000
# RSS growth allowed over the stream: far below what keeping the stream would take
# (10^6 x 5 float64 = 38 MiB of samples), far above allocator noise
MAX_GROWTH_MIB = 16.0


def test_soak_one_million_samples_reliable_zero_lost_flat_memory(tmp_path):
    require_netns()
    env = ros_env(tmp_path, TRIBODYN_SOAK_SAMPLES=SAMPLES, TRIBODYN_SOAK_RTF=4, TRIBODYN_SOAK_DIR=tmp_path / "soak")
    p = run([PY, "-m", "bench", "soak"], env, timeout=240)
    print(p.stdout)
    r = json.loads([ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")][-1][len("RESULT "):])
    assert r["samples"] >= SAMPLES and r["channels"] == 5
    assert r["samples_recorded"] == r["samples"] and r["lost_samples"] == 0, r
    assert r["lost_blocks"] == 0 and r["duplicates"] == 0 and r["in_order"], r
    assert r["blocks_recorded"] == r["blocks"] == r["recorded_messages"]["/tribodyn/dte"], r
    assert all(c == 0 for c in r["node_exit_codes"].values()), r["node_exit_codes"]
    for name in ("sensor_publisher", "recorder"):
        assert r[f"rss_{name}_mib"]["growth"] < MAX_GROWTH_MIB, (name, r[f"rss_{name}_mib"])
