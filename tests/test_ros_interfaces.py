"""tribodyn_msgs builds and works across processes; the loopback-only DDS profile is applied."""
from __future__ import annotations

import json
import os
import re
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from ros_support import LEAK_CHECK, PY, ROOT, have_tcpdump, require_netns, ros_env, run, start
from tribodyn import ros_env as re_mod

pytestmark = pytest.mark.ros
PROBE = str(ROOT / "tests" / "ros_probe.py")
NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_interface_package_imports_and_carries_the_exchange_contract():
    from tribodyn_msgs import msg
    from tribodyn.core.exchange import PairKinematics, PairLubrication
    req = msg.EngagementRequest()
    for f in PairKinematics.__dataclass_fields__:          # every contract array/scalar is carried
        assert hasattr(req, f), f
    rep = msg.EngagementReply()
    for f in PairLubrication.__dataclass_fields__:
        assert hasattr(rep, f), f
    for f in ("run_id", "iteration", "attempt", "config_digest"):
        assert hasattr(req, f) and hasattr(rep, f)
    assert hasattr(rep.diagnostics, "h_min_m") and hasattr(rep.diagnostics, "p_max_pa")
    s = msg.SolutionSummary()
    for f in ("converged", "iterations", "residual_history", "dte_rms_m", "fby_rms_n", "fbx_rms_n", "contact_loss"):
        assert hasattr(s, f)
    b = msg.SensorBlock(sample_rate_hz=51200.0, channel_names=["fbx1", "dte"], samples=[1.0, 2.0, 3.0, 4.0])
    assert b.samples.typecode == "d" and len(b.samples) == 4
    assert hasattr(msg.DynamicTransmissionError(), "dte_m")
    # the installed .msg texts (MCAP schemas) are in the venv share directory
    share = Path(os.environ.get("VIRTUAL_ENV", Path(PY).parent.parent)) / "share" / "tribodyn_msgs" / "msg"
    assert (share / "SensorBlock.msg").is_file()


def test_loopback_env_and_profile_content():
    env = re_mod.apply_loopback_env({"HOME": "/root", "ROS_STATIC_PEERS": "10.0.0.1", "ROS_LOCALHOST_ONLY": "0"})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert env["RMW_IMPLEMENTATION"] == "rmw_fastrtps_cpp"
    assert "ROS_STATIC_PEERS" not in env and "ROS_LOCALHOST_ONLY" not in env
    # Fast DDS 2.14 (the Jazzy wheels) reads FASTRTPS_DEFAULT_PROFILES_FILE; Fast DDS 3 the FASTDDS_ name
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"]
    assert re_mod.is_loopback_env(env)
    # the user's deliberate override leaves everything untouched
    user = {"TRIBODYN_DDS_OVERRIDE": "1", "ROS_STATIC_PEERS": "10.0.0.1"}
    assert re_mod.apply_loopback_env(dict(user)) == user
    assert not re_mod.is_loopback_env(user)

    root = ET.parse(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).getroot()
    transports = {t.find(NS + "transport_id").text: t for t in root.iter(NS + "transport_descriptor")}
    kinds = {t.find(NS + "type").text: t for t in transports.values()}
    assert set(kinds) == {"UDPv4", "SHM"}
    wl = [a.text for a in kinds["UDPv4"].iter(NS + "address")]
    assert wl == ["127.0.0.1"]
    parts = [p for p in root.iter(NS + "participant") if p.get("is_default_profile") == "true"]
    assert len(parts) == 1
    rtps = parts[0].find(NS + "rtps")
    assert rtps.find(NS + "useBuiltinTransports").text.strip() == "false"
    assert {t.text for t in rtps.find(NS + "userTransports")} == set(transports)
    peers = [a.text for a in rtps.find(NS + "builtin").find(NS + "initialPeersList").iter(NS + "address")]
    assert peers == ["127.0.0.1"]


def test_every_ros_node_module_applies_the_profile_before_rclpy():
    mods = sorted((ROOT / "ros_nodes").glob("*.py")) + sorted((ROOT / "tribodyn" / "commands").glob("*.py"))
    checked = 0
    for p in mods:
        text = p.read_text()
        m = re.search(r"^\s*(import rclpy|from rclpy)", text, re.M)
        if not m:
            continue
        checked += 1
        before = text[:m.start()]
        assert "apply_loopback_env(" in before, f"{p.name} imports rclpy before apply_loopback_env()"
    assert checked >= 1 or not any((ROOT / "ros_nodes").glob("*_node.py"))


def _udp_binds(pid: int) -> list[str]:
    out = subprocess.run(["ss", "-uapnH"], capture_output=True, text=True).stdout
    return [line.split()[3] for line in out.splitlines() if f"pid={pid}," in line]


def _binds_of_publisher(env) -> list[str]:
    p = start([PY, PROBE, "pub", "/tribodyn_probe", "2.5"], env)
    try:
        deadline = time.monotonic() + 20
        binds = []
        while time.monotonic() < deadline:
            time.sleep(0.3)
            binds = _udp_binds(p.pid)
            if any(b.endswith(":7410") or b.endswith(":7411") for b in binds):
                break
        return binds
    finally:
        p.communicate(timeout=30)


def test_fastdds_really_loads_the_profile(tmp_path):
    """Observable effect of the XML: the RTPS receive sockets bind to 127.0.0.1, no multicast
    discovery socket (port 7400) exists. Without the profile (deliberate override) they bind to
    0.0.0.0, which shows the check can fail."""
    require_netns()
    binds = _binds_of_publisher(ros_env(tmp_path))
    rtps = [b for b in binds if 7400 <= int(b.rsplit(":", 1)[1]) < 7700]
    assert rtps, binds
    assert all(b.startswith("127.0.0.1:") for b in rtps), binds
    assert not any(b.endswith(":7400") for b in binds), binds
    env = ros_env(tmp_path)
    for v in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env.pop(v)
    env["TRIBODYN_DDS_OVERRIDE"] = "1"
    binds = _binds_of_publisher(env)
    assert any(b.startswith("0.0.0.0:74") for b in binds), binds


def test_message_crosses_processes_over_dds(tmp_path):
    require_netns()
    env = ros_env(tmp_path)
    pub = start([PY, PROBE, "pub", "/tribodyn_probe_x", "15"], env)
    try:
        sub = run([PY, PROBE, "sub", "/tribodyn_probe_x", "15"], env, timeout=40)
    finally:
        pub.terminate()
        pub.communicate(timeout=20)
    got = json.loads(sub.stdout.strip().splitlines()[-1])
    assert got == {"run_id": "probe", "iteration": 7, "config_digest": "abc", "mesh_frequency_hz": 3000.0,
                   "engagement_position": [0.0, 0.5, 1.0], "load_n": [1.0, 2.0, 3.0]}


def test_dds_leak_check_prints_zero_for_a_publisher(tmp_path):
    require_netns()
    if not have_tcpdump():
        if os.environ.get("TRIBODYN_REQUIRE_LEAK_CHECK") == "1":   # set by .ci/run, which installs tcpdump
            pytest.fail("tcpdump not installed: dds-leak-check cannot run (apt-get install -y tcpdump)")
        pytest.skip("tcpdump not installed: dds-leak-check cannot run (apt-get install -y tcpdump)")
    env = ros_env(tmp_path)
    p = run([str(LEAK_CHECK), PY, PROBE, "pub", "/tribodyn_probe_leak", "3"], env, timeout=60, check=False)
    assert "packets that left loopback: 0" in p.stdout, p.stdout + p.stderr
    assert p.returncode == 0
