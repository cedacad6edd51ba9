"""The node suite end to end, multi-process, inside the private network namespace.

One `tribodyn up` run on a small grid (module fixture) serves several checks: it converges over
ROS to the in-process result, streams to a separate subscriber, records every topic to an MCAP
that mcap_ros2 decodes, and writes the rerun dashboard. Every process has a hard timeout.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ros_support import (LEAK_CHECK, PY, ROOT, core_fingerprint, have_tcpdump, reference_solution, require_netns,
                          ros_env, run, start)

pytestmark = pytest.mark.ros

SMALL = ["dynamics.positions_per_cycle=64", "ehl.grid_points=128"]
DURATION = 0.5
RATE = 51200.0
TRIBODYN = [PY, "-m", "tribodyn"]
LISTENER = str(ROOT / "tests" / "ros_listener.py")
STREAM_TOPICS = ["/tribodyn/sensors", "/tribodyn/dte", "/tribodyn/bearing1/wrench", "/tribodyn/bearing2/wrench",
                 "/clock"]
REFERENCE = ROOT / "recordings" / "reference" / "paper_example_small.mcap"


def _set_args(items):
    out = []
    for s in items:
        out += ["--set", s]
    return out


def _small_config():
    from tribodyn.core.config import load_config
    return load_config(None, {k: int(v) for k, v in (s.split("=") for s in SMALL)})


def _start_listener(env, out: Path, topics, max_s=240, idle_s=4.0):
    p = start([PY, LISTENER, str(out), str(max_s), str(idle_s), *topics], env)
    line = p.stdout.readline()
    assert line.strip() == "ready", line + p.stderr.read()
    return p


def _decode(path: Path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        msgs = [(ch.topic, sch, m, d) for sch, ch, m, d in reader.iter_decoded_messages(log_time_order=True)]
    return summary, msgs


@pytest.fixture(scope="module")
def up_run(tmp_path_factory):
    require_netns()
    fp = core_fingerprint()
    tmp = tmp_path_factory.mktemp("up")
    env = ros_env(tmp)
    listen_out = tmp / "listener.json"
    lst = _start_listener(env, listen_out, STREAM_TOPICS)
    try:
        p = run([*TRIBODYN, "up", *_set_args(SMALL), "--duration", str(DURATION), "--record", str(tmp / "run.mcap"),
                 "--subscribers", "1", "--json"], env, timeout=400, check=False)
    finally:
        lst.communicate(timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    return {"tmp": tmp, "out": out, "stderr": p.stderr, "listener": json.loads(listen_out.read_text()),
            "mcap": tmp / "run.mcap", "rrd": tmp / "run.rrd", "env": env, "core": fp}


def test_up_converges_streams_and_records(up_run):
    out = up_run["out"]
    assert out["converged"] is True and out["iterations"] >= 1
    assert out["residual_history"][-1] < 1e-5
    n = int(round(DURATION * RATE))
    assert int(out["stream"]["samples"]) == n
    assert int(out["stream"]["blocks"]) == int(np.ceil(n / 1024))
    assert Path(out["recording"]).is_file() and Path(out["rerun"]).is_file()
    assert all(c == 0 for c in out["node_exit_codes"].values()), out["node_exit_codes"]
    # the human output names the files
    assert str(up_run["mcap"]) in up_run["stderr"] and str(up_run["rrd"]) in up_run["stderr"]


def test_ros_result_equals_in_process(up_run):
    """Same residual history and rms as tribodyn.core.coupling.solve_coupled, to round-off."""
    ref = reference_solution({k: int(v) for k, v in (s.split("=") for s in SMALL)}, up_run["core"])
    s = ref["summary"]
    out = up_run["out"]
    assert out["iterations"] == s["iterations"]
    np.testing.assert_allclose(out["residual_history"], s["residual_history"], rtol=1e-9, atol=0)
    for k in ("dte_rms_m", "fby_rms_n", "fbx_rms_n", "contact_loss"):
        np.testing.assert_allclose(out[k], s[k], rtol=1e-12, atol=1e-300, err_msg=k)
    # the periodic response carried by the recorded SolutionSummary equals the in-process one
    _, msgs = _decode(up_run["mcap"])
    sol = [d for t, _, _, d in msgs if t == "/tribodyn/solution"]
    assert len(sol) == 1
    for name, b in ref["arrays"].items():
        a, b = np.asarray(getattr(sol[0], name)), np.asarray(b)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)), err_msg=name)
    np.testing.assert_allclose(np.asarray(sol[0].pair_sliding_friction_n).reshape(sol[0].pairs, -1),
                               np.asarray(ref["pair_sliding_friction_n"]), rtol=1e-12, atol=1e-12)


def test_separate_subscriber_receives_the_sensor_topics(up_run):
    got = up_run["listener"]
    n = int(round(DURATION * RATE))
    blocks = int(np.ceil(n / 1024))
    s = got["/tribodyn/sensors"]
    assert s["channels"] == ["fbx1", "fby1", "fbx2", "fby2", "dte"]
    assert s["sequence"] == list(range(blocks)), "lost or reordered sensor blocks"
    assert s["samples"] == n
    assert got["/tribodyn/dte"]["count"] == blocks
    for b in ("bearing1", "bearing2"):
        assert got[f"/tribodyn/{b}/wrench"]["count"] == int(DURATION * 500) + 1
    assert got["/clock"]["count"] >= 1


def test_mcap_decodes_with_mcap_ros2_and_holds_every_topic(up_run):
    from tribodyn.ros_nodes.msgdefs import parse_qos_yaml
    summary, msgs = _decode(up_run["mcap"])
    topics = {ch.topic: ch for ch in summary.channels.values()}
    expected = {"/tribodyn/engagement_request", "/tribodyn/engagement_reply", "/tribodyn/ehl_snapshot",
                "/tribodyn/solution", "/tribodyn/sensors", "/tribodyn/dte", "/tribodyn/bearing1/wrench",
                "/tribodyn/bearing2/wrench", "/clock", "/diagnostics"}
    assert expected <= set(topics), expected - set(topics)
    counts = summary.statistics.channel_message_counts
    for t in expected:
        ch = topics[t]
        assert counts.get(ch.id, 0) > 0, t
        assert ch.message_encoding == "cdr"
        sch = summary.schemas[ch.schema_id]
        assert sch.encoding == "ros2msg" and "/msg/" in sch.name
        qos = parse_qos_yaml(ch.metadata["offered_qos_profiles"])
        assert qos and ch.metadata.get("topic_type_hash", "").startswith("RIHS01_")
    assert parse_qos_yaml(topics["/tribodyn/sensors"].metadata["offered_qos_profiles"])[0]["reliability"] == "best_effort"
    sol_qos = parse_qos_yaml(topics["/tribodyn/solution"].metadata["offered_qos_profiles"])[0]
    assert sol_qos["durability"] == "transient_local" and sol_qos["reliability"] == "reliable"
    # full concatenated definitions, ours and the standard ones
    text = summary.schemas[topics["/tribodyn/engagement_reply"].schema_id].data.decode()
    assert "MSG: std_msgs/Header" in text and "MSG: builtin_interfaces/Time" in text
    assert "MSG: tribodyn_msgs/EhlDiagnostics" in text
    assert all(ci.compression == "zstd" for ci in summary.chunk_indexes)
    # every decoded message is complete; the exchange alternates request / reply per iteration
    reqs = [d for t, _, _, d in msgs if t == "/tribodyn/engagement_request"]
    reps = [d for t, _, _, d in msgs if t == "/tribodyn/engagement_reply" and d.status != 2]   # not heartbeats
    assert [r.iteration for r in reqs] == list(range(1, up_run["out"]["iterations"] + 1))
    assert [r.iteration for r in reps] == [r.iteration for r in reqs]
    assert all(len(r.load_n) == len(r.engagement_position) > 1 for r in reqs)
    # the recorder got the same sensor blocks as the separate subscriber, byte for byte
    from mcap.reader import make_reader
    with open(up_run["mcap"], "rb") as f:
        rec = [hashlib.sha1(m.data).hexdigest() for _, ch, m in make_reader(f).iter_messages(
            topics=["/tribodyn/sensors"], log_time_order=True)]
    assert rec == up_run["listener"]["/tribodyn/sensors"]["sha1"]


EXPECTED_ENTITIES = {"/sensors/dte", "/sensors/fbx1", "/sensors/fby1", "/sensors/fbx2", "/sensors/fby2",
                     "/cycle/dte_m", "/cycle/mesh_force_n", "/convergence/residual", "/convergence/residual_log10",
                     "/pairs/pair0/sliding_friction_n", "/pairs/pair0/rolling_friction_n",
                     "/pairs/pair0/mesh_damping_ns_per_m", "/pairs/pair1/sliding_friction_n", "/summary"}


def _entities(rrd: Path) -> set:
    import rerun as rr
    store = rr.chunk.RrdReader(str(rrd)).stream().collect()
    return set(store.schema().entity_paths())


def test_rrd_holds_the_dashboard_entities(up_run):
    rerun_cli = Path(PY).parent / "rerun"
    v = run([str(rerun_cli), "rrd", "verify", str(up_run["rrd"])], up_run["env"], timeout=120, check=False)
    assert v.returncode == 0 and "without error" in v.stdout + v.stderr, v.stdout + v.stderr
    ents = _entities(up_run["rrd"])
    assert EXPECTED_ENTITIES <= ents, EXPECTED_ENTITIES - ents
    assert any(e.startswith("/ehl/pressure/") for e in ents) and any(e.startswith("/ehl/film/") for e in ents)


def test_rerun_cli_converts_the_recording(up_run):
    out = up_run["tmp"] / "converted.rrd"
    p = run([*TRIBODYN, "rerun", str(up_run["mcap"]), "--output", str(out), "--json"], up_run["env"], timeout=120)
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["solution"] == 1 and res["sensor_block"] == int(np.ceil(DURATION * RATE / 1024))
    assert EXPECTED_ENTITIES <= _entities(out)


def test_replay_delivers_the_reference_recording(tmp_path):
    require_netns()
    from mcap.reader import make_reader
    assert REFERENCE.is_file()
    with open(REFERENCE, "rb") as f:
        reader = make_reader(f)
        want = {}
        for _, ch, m in reader.iter_messages(log_time_order=True):
            want.setdefault(ch.topic, []).append(hashlib.sha1(m.data).hexdigest())
    topics = ["/tribodyn/engagement_request", "/tribodyn/engagement_reply", "/tribodyn/solution",
              "/tribodyn/sensors", "/tribodyn/dte", "/tribodyn/bearing1/wrench", "/tribodyn/ehl_snapshot"]
    env = ros_env(tmp_path)
    out = tmp_path / "replayed.json"
    lst = _start_listener(env, out, topics, max_s=120, idle_s=3.0)
    try:
        p = run([*TRIBODYN, "replay", str(REFERENCE), "--rate", "2", "--wait-subscribers", "1",
                 "--wait-topic", "/tribodyn/sensors", "--json"], env, timeout=120)
    finally:
        lst.communicate(timeout=60)
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["messages"] == sum(len(v) for v in want.values())
    got = json.loads(out.read_text())
    for t in topics:
        assert got[t]["sha1"] == want[t], f"{t}: got {got[t]['count']} of {len(want[t])} messages (or other bytes)"


def test_reference_recording_matches_the_current_interfaces():
    """Regenerate recordings/reference (its README) when tribodyn_msgs changes."""
    from mcap.reader import make_reader
    from tribodyn.ros_nodes.msgdefs import full_definition
    with open(REFERENCE, "rb") as f:
        summary = make_reader(f).get_summary()
    for sch in summary.schemas.values():
        assert sch.data.decode() == full_definition(sch.name), f"{sch.name} changed since the reference recording"


def test_up_rejects_bad_input_in_one_line(tmp_path):
    env = ros_env(tmp_path)
    for args, opt in ((["--duration", "-1"], "--duration"), (["--mesh-frequency", "nan"], "--mesh-frequency"),
                      (["--record", str(tmp_path / "x.txt")], "--record"), (["--rq", "-0.3"], "--rq")):
        p = run([*TRIBODYN, "up", *args], env, timeout=60, check=False)
        assert p.returncode == 2, (args, p.stdout, p.stderr)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and opt in lines[0] and "Traceback" not in p.stderr, p.stderr
    for args in ([str(tmp_path / "missing.mcap")], ):
        for cmd in ("replay", "rerun"):
            p = run([*TRIBODYN, cmd, *args], env, timeout=60, check=False)
            assert p.returncode == 2 and "FILE.mcap" in p.stderr and "Traceback" not in p.stderr


def test_commands_without_ros_never_import_rclpy():
    code = ("import sys; from tribodyn.cli import build_parser, main; build_parser(); "
            "main(['config', 'show', '--json']); assert 'rclpy' not in sys.modules, 'rclpy imported'")
    p = run([PY, "-c", code], ros_env(), timeout=60)
    assert p.returncode == 0


def test_up_reliable_stream_records_every_block_with_reliable_qos(tmp_path):
    require_netns()
    from tribodyn.ros_nodes.msgdefs import parse_qos_yaml
    env = ros_env(tmp_path)
    mcap = tmp_path / "rel.mcap"
    p = run([*TRIBODYN, "up", "--uncoupled", *_set_args(SMALL), "--duration", "0.5", "--real-time-factor", "0",
             "--reliable-stream", "--record", str(mcap), "--json"], env, timeout=300, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    blocks = int(out["stream"]["blocks"])
    assert blocks == int(np.ceil(int(round(0.5 * RATE)) / 1024))
    summary, msgs = _decode(mcap)
    seq = [int(d.sequence) for t, _, _, d in msgs if t == "/tribodyn/sensors"]
    # as fast as the machine goes (real-time factor 0) and still nothing lost
    assert seq == list(range(blocks)), seq
    ch = next(c for c in summary.channels.values() if c.topic == "/tribodyn/sensors")
    assert all(q["reliability"] == "reliable" for q in parse_qos_yaml(ch.metadata["offered_qos_profiles"])), ch.metadata


def test_dds_leak_check_prints_zero_for_tribodyn_up(tmp_path):
    require_netns()
    if not have_tcpdump():
        if os.environ.get("TRIBODYN_REQUIRE_LEAK_CHECK") == "1":   # set by .ci/run, which installs tcpdump
            pytest.fail("tcpdump not installed: dds-leak-check cannot run (apt-get install -y tcpdump)")
        pytest.skip("tcpdump not installed: dds-leak-check cannot run (apt-get install -y tcpdump)")
    env = ros_env(tmp_path)
    p = run([str(LEAK_CHECK), *TRIBODYN, "up", "--uncoupled", *_set_args(SMALL), "--duration", "0.2",
             "--record", str(tmp_path / "leak.mcap")], env, timeout=300, check=False)
    assert "packets that left loopback: 0" in p.stdout, p.stdout + p.stderr
    assert "command exited" not in p.stderr, p.stderr
