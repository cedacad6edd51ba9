"""A run takes only its own results (issue: run isolation on the ROS graph).

Inside the private network namespace: a participant that publishes a forged solution, reply,
request and sensor blocks of another run during `tribodyn up` changes nothing (the run's result
equals the in-process one, the forged messages are dropped, counted on /diagnostics and not
recorded); a second `tribodyn up` on the same ROS domain refuses in one line (exit 2) while the
first one runs on undisturbed.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from ros_support import PY, ROOT, core_fingerprint, reference_solution, require_netns, ros_env, run, start

pytestmark = pytest.mark.ros

SMALL = ["dynamics.positions_per_cycle=64", "ehl.grid_points=128"]
TRIBODYN = [PY, "-m", "tribodyn"]

# publishes another run's messages, with forged figures, every 0.2 s for at most MAX_S seconds
FORGER = r"""
import sys, time
import numpy as np
from tribodyn.ros_env import apply_loopback_env
apply_loopback_env()
import rclpy
from tribodyn.ros_nodes._common import EXCHANGE_QOS, LATCHED_QOS, STREAM_QOS, Stop, farray, init
from tribodyn_msgs.msg import EngagementReply, EngagementRequest, SensorBlock, SolutionSummary
init([])
node = rclpy.create_node("forger", namespace="tribodyn")
sol_pub = node.create_publisher(SolutionSummary, "solution", LATCHED_QOS)
rep_pub = node.create_publisher(EngagementReply, "engagement_reply", EXCHANGE_QOS)
req_pub = node.create_publisher(EngagementRequest, "engagement_request", EXCHANGE_QOS)
blk_pub = node.create_publisher(SensorBlock, "sensors", STREAM_QOS)
n = 32
tau = np.arange(n) / n
sol = SolutionSummary(run_id="evil0123456789", converged=True, iterations=1, mesh_frequency_hz=1234.0,
                      dte_rms_m=1.0, cycle_position=farray(tau), residual_history=farray([1e-9]), summary_json="{}")
for name in ("fbx1_n", "fby1_n", "fbx2_n", "fby2_n", "dte_m", "mesh_force_n"):
    setattr(sol, name, farray(np.sin(2 * np.pi * tau)))
s = np.linspace(0.0, 1.6, 16)
rep = EngagementReply(run_id="evil0123456789", iteration=1, status=EngagementReply.STATUS_OK,
                      engagement_position=farray(s), mesh_damping_ns_per_m=farray(s), sliding_friction_n=farray(s),
                      rolling_friction_n=farray(s))
req = EngagementRequest(run_id="evil0123456789", iteration=1, config_json="{}", config_digest="0" * 64)
blk = SensorBlock(run_id="evil0123456789", sample_rate_hz=51200.0, channel_names=["fbx1", "fby1", "fbx2", "fby2", "dte"],
                  samples=farray(np.full(5 * 64, 7.0)))
print("ready", flush=True)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end and not Stop.requested:
    for pub, m in ((sol_pub, sol), (rep_pub, rep), (req_pub, req), (blk_pub, blk)):
        pub.publish(m)
    rclpy.spin_once(node, timeout_sec=0.2)
node.destroy_node()
rclpy.shutdown()
"""


def _set_args(items):
    return [a for s in items for a in ("--set", s)]


def _messages(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None, f"{path}: no summary"
        return [(ch.topic, d) for _, ch, _, d in reader.iter_decoded_messages()]


def test_forged_and_foreign_messages_during_a_run_are_dropped_and_the_result_is_the_runs_own(tmp_path):
    require_netns()
    fp = core_fingerprint()
    env = ros_env(tmp_path)
    forger = start([PY, "-c", FORGER, "300"], env)
    try:
        assert forger.stdout.readline().strip() == "ready", forger.stderr.read()
        p = run([*TRIBODYN, "up", *_set_args(SMALL), "--duration", "0.2", "--record", str(tmp_path / "run.mcap"),
                 "--json"], env, timeout=400, check=False)
    finally:
        forger.terminate()
        forger.communicate(timeout=60)
    assert p.returncode == 0, p.stdout + p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["converged"] is True and not out["run_id"].startswith("evil")
    assert out["foreign_messages_ignored"] >= 1          # the forged solution reached `up`, which ignored it
    ref = reference_solution({k: int(v) for k, v in (s.split("=") for s in SMALL)}, fp)["summary"]
    assert out["iterations"] == ref["iterations"]
    for k in ("dte_rms_m", "fby_rms_n", "fbx_rms_n"):
        np.testing.assert_allclose(out[k], ref[k], rtol=1e-12, atol=0, err_msg=k)
    msgs = _messages(tmp_path / "run.mcap")
    for topic in ("/tribodyn/solution", "/tribodyn/sensors", "/tribodyn/engagement_request",
                  "/tribodyn/engagement_reply"):
        ids = {d.run_id for t, d in msgs if t == topic}
        assert ids == {out["run_id"]}, (topic, ids)      # recorded: this run's messages only
    drops = {(st.name, kv.value) for t, d in msgs if t == "/diagnostics" for st in d.status
             if st.message.startswith("dropped a message of another run") for kv in st.values if kv.key == "run_id"}
    names = {name for name, run_id in drops if run_id == "evil0123456789"}
    # counted on /diagnostics by the EHL node (request), the sensor publisher (solution), the recorder
    assert {"/tribodyn/ehl", "/tribodyn/sensor_publisher", "/tribodyn/recorder"} <= names, drops


def test_a_second_up_on_the_same_domain_refuses_in_one_line_and_the_first_runs_on(tmp_path):
    require_netns()
    env = ros_env(tmp_path)
    first = start([*TRIBODYN, "up", *_set_args(SMALL), "--duration", "0.2", "--record", str(tmp_path / "a.mcap"),
                   "--json"], env)
    try:
        line = first.stderr.readline()                 # printed once the domain is held
        assert line.startswith("tribodyn up: fm = "), line + first.stderr.read()
        second = run([*TRIBODYN, "up", *_set_args(SMALL), "--duration", "0.2", "--record", str(tmp_path / "b.mcap")],
                     env, timeout=120, check=False)
        out, err = first.communicate(timeout=400)
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()
    assert second.returncode == 2, second.stdout + second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and "ROS_DOMAIN_ID" in lines[0] and "another tribodyn up" in lines[0], lines
    assert not (tmp_path / "b.mcap").exists()
    assert first.returncode == 0, out + err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["converged"] is True and res["foreign_messages_ignored"] == 0
    assert {d.run_id for t, d in _messages(tmp_path / "a.mcap") if t == "/tribodyn/solution"} == {res["run_id"]}


def test_up_warns_of_a_suite_node_on_the_graph_but_does_not_refuse_on_it():
    """The graph still lists a killed suite's nodes until their lease ends: a rerun right after a
    crash must not be refused for them (the lock decides), only told."""
    from types import SimpleNamespace
    from tribodyn.commands.up import suite_on_graph
    graph = [("up", "/tribodyn"), ("ehl", "/tribodyn"), ("dynamics", "/other")]
    assert suite_on_graph(SimpleNamespace(get_node_names_and_namespaces=lambda: graph)) == "/tribodyn/ehl"
    assert suite_on_graph(SimpleNamespace(get_node_names_and_namespaces=lambda: graph[:1] + graph[2:])) == ""


# publishes one run's solution then 8 of another run's before its reader is spun once, and prints
# the run ids each reader takes: the readers of a latched topic (LATCHED_READER_QOS) against a
# depth-1 reader
BURST = r"""
import json, time
from tribodyn.ros_env import apply_loopback_env
apply_loopback_env()
import rclpy
from tribodyn.ros_nodes._common import LATCHED_QOS, LATCHED_READER_QOS, init
from tribodyn_msgs.msg import SolutionSummary
init([])
node = rclpy.create_node("burst", namespace="tribodyn_burst")
pub = node.create_publisher(SolutionSummary, "solution", LATCHED_QOS)
got = {"reader": [], "depth1": []}
node.create_subscription(SolutionSummary, "solution", lambda m: got["reader"].append(m.run_id), LATCHED_READER_QOS)
node.create_subscription(SolutionSummary, "solution", lambda m: got["depth1"].append(m.run_id), LATCHED_QOS)
end = time.monotonic() + 10.0
while time.monotonic() < end and pub.get_subscription_count() < 2:
    time.sleep(0.05)
for rid in ["own"] + [f"other{i}" for i in range(8)]:
    pub.publish(SolutionSummary(run_id=rid))
time.sleep(1.0)                          # delivered into the readers' queues, none taken yet
end = time.monotonic() + 3.0
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
print(json.dumps(got), flush=True)
node.destroy_node()
rclpy.shutdown()
"""


def test_a_latched_topic_reader_keeps_its_runs_message_under_a_burst_of_another_runs(tmp_path):
    # the suite's readers of /tribodyn/solution (sensor publisher, rerun and foxglove bridges, up)
    # queue 16 messages: a burst of forged ones arriving before the executor runs cannot evict the
    # run's own, which a depth-1 reader loses (the forged-messages run above, on a loaded machine)
    require_netns()
    p = run([PY, "-c", BURST], ros_env(tmp_path), timeout=60)
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["reader"] == ["own"] + [f"other{i}" for i in range(8)], got
    assert got["depth1"] == ["other7"], got
