"""ROS suite benchmark (run inside ../shared/tools/netns-run: `make bench` or
`../shared/tools/netns-run .venv/bin/python -m bench ros`).

1. Coupled solve over ROS (EHL and dynamics nodes, separate processes, one exchange a
   iteration) vs in process (tribodyn.core.coupling.solve_coupled), both warm (numba compiled),
   interleaved (in process, then over ROS through the dynamics node's ~/solve service, 3 times)
   so that the load of a shared machine hits both alike: ratio of the medians; target <= 1.10.
2. Sustained sensor stream: the sensor publisher streams at real time (real_time_factor 1) at
   increasing per-channel rates (5 channels, batched ~50 blocks/s); a subscriber in another
   process (this one) counts blocks by sequence number: loss and received rate, plus the
   publisher's CPU (process time / wall time while streaming). Target >= 100 kS/s per channel
   with no loss.
Grid: TRIBODYN_BENCH_ROS_SET (comma-separated SECTION.KEY=VALUE; default a medium grid,
positions_per_cycle=128, ehl.grid_points=256); TRIBODYN_BENCH_ROS_FULL=1 uses the paper's
full default resolution (minutes per solve).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

from tribodyn.ros_env import apply_loopback_env, loopback_env

apply_loopback_env()

RATES = (51200.0, 102400.0, 204800.0, 409600.0, 819200.0, 1638400.0)
STREAM_S = 3.0
WARM_RUNS = 2


def _overrides() -> list[str]:
    if os.environ.get("TRIBODYN_BENCH_ROS_FULL") == "1":
        return []
    raw = os.environ.get("TRIBODYN_BENCH_ROS_SET", "dynamics.positions_per_cycle=128,ehl.grid_points=256")
    return [s for s in raw.split(",") if s]


def _config(overrides):
    from tribodyn.core.config import load_config
    ov = {}
    for s in overrides:
        k, v = s.split("=", 1)
        ov[k] = int(v) if v.lstrip("-").isdigit() else float(v)
    return load_config(None, ov)


def _timed_solve(cfg):
    from tribodyn.core.coupling import solve_coupled
    t0 = time.perf_counter()
    r = solve_coupled(cfg)
    return time.perf_counter() - t0, r.summary()


def main():
    overrides = _overrides()
    print(f"grid overrides: {overrides or 'none (full resolution)'}; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs (timings on a shared machine are noisy)", flush=True)
    cfg = _config(overrides)
    t_compile, ref = _timed_solve(cfg)              # compiles (numba) in this process
    print(f"in process warm-up {t_compile:.2f} s: {ref['iterations']} iterations, residuals "
          f"{ref['residual_history']}", flush=True)

    from tribodyn.ros_nodes import _common as rc
    from tribodyn.ros_nodes.supervisor import NodeSpec, Supervisor
    import rclpy
    from rclpy.qos import QoSProfile
    from rclpy.serialization import deserialize_message
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger
    from tribodyn_msgs.msg import SensorBlock, SolutionSummary

    work = tempfile.mkdtemp(prefix="tribodyn-bench-ros-")
    ov = ["-p", "overrides:=[" + ",".join(overrides) + "]"] if overrides else []
    sup = Supervisor([NodeSpec("ehl", "tribodyn.ros_nodes.ehl_node", []),
                      NodeSpec("dynamics", "tribodyn.ros_nodes.dynamics_node",
                               ["-p", "repeat:=1", *ov], restart=False)],
                     log_dir=os.path.join(work, "logs"))
    rc.init([])
    node = rclpy.create_node("bench", namespace="tribodyn")
    sols, complete = [], {}
    node.create_subscription(SolutionSummary, "solution", sols.append, rc.LATCHED_QOS)

    def on_diag(arr):
        for st in arr.status:
            if st.name.endswith("/sensor_publisher") and st.message == "stream complete":
                complete.update({kv.key: kv.value for kv in st.values})
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, rc.DIAG_QOS)
    blocks = {"seq": [], "samples": 0, "t_first": None, "t_last": None}

    def on_block(data):
        m = deserialize_message(bytes(data), SensorBlock)
        now = time.monotonic()
        blocks["seq"].append(int(m.sequence))
        blocks["samples"] += len(m.samples) // max(1, len(m.channel_names))
        blocks["t_first"] = blocks["t_first"] or now
        blocks["t_last"] = now
    q = rc.STREAM_QOS
    node.create_subscription(SensorBlock, "sensors", on_block,
                             QoSProfile(history=q.history, depth=1000, reliability=q.reliability,
                                        durability=q.durability), raw=True)
    try:
        sup.start()
        end = time.monotonic() + 3600
        def wait_solutions(n):
            while len(sols) < n and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
                sup.poll()
            if len(sols) < n:
                raise RuntimeError("no solution from the dynamics node")
        wait_solutions(1)                                   # the nodes' warm-up run
        print(f"over ROS warm-up {sols[0].solve_wall_s:.2f} s", flush=True)
        client = node.create_client(Trigger, "/tribodyn/dynamics/solve")
        client.wait_for_service(timeout_sec=30)
        t_in, t_ros = [], []
        for i in range(WARM_RUNS + 1):
            t, summ = _timed_solve(cfg)
            t_in.append(t)
            fut = client.call_async(Trigger.Request())
            rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
            wait_solutions(2 + i)
            t_ros.append(sols[-1].solve_wall_s)
            print(f"  pair {i + 1}: in process {t:.2f} s, over ROS {t_ros[-1]:.2f} s "
                  f"(load average {os.getloadavg()[0]:.2f})", flush=True)
        same = [list(s.residual_history) == ref["residual_history"] for s in sols]
        med_in, med_ros = sorted(t_in)[len(t_in) // 2], sorted(t_ros)[len(t_ros) // 2]
        print(f"residual history over ROS identical to in process: {same}", flush=True)
        print(f"RESULT coupled solve ROS / in process (warm, interleaved, median of {len(t_in)}): "
              f"{med_ros:.3f} s / {med_in:.3f} s = {med_ros / med_in:.3f}x (target <= 1.10)", flush=True)

        print("sensor stream (5 channels, real time, batched ~50 blocks/s):", flush=True)
        for rate in RATES:
            block = max(256, int(rate / 50))
            blocks.update(seq=[], samples=0, t_first=None, t_last=None)
            complete.clear()
            cmd = [sys.executable, "-m", "tribodyn.ros_nodes.sensor_publisher", "--ros-args",
                   "-p", f"sample_rate_hz:={rate}", "-p", f"block_size:={block}", "-p", f"duration_s:={STREAM_S}",
                   "-p", "exit_after_stream:=true", "-p", "wait_for_subscribers:=1", "-p", "wrench_rate_hz:=500.0"]
            p = subprocess.Popen(cmd, env=loopback_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            end = time.monotonic() + STREAM_S + 60
            while (p.poll() is None or not complete) and time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.01)
            t_stop = time.monotonic() + 0.5
            while time.monotonic() < t_stop:
                rclpy.spin_once(node, timeout_sec=0.01)
            if p.poll() is None:
                p.kill()
            sent = int(complete.get("blocks", 0))
            got = len(set(blocks["seq"]))
            wall = float(complete.get("wall_s", "nan"))
            cpu = float(complete.get("cpu_s", "nan"))
            rx_rate = blocks["samples"] / wall if wall > 0 else float("nan")
            print(f"RESULT stream {rate / 1e3:8.1f} kS/s/channel, blocks of {block}: sent {sent}, received {got}, "
                  f"lost {sent - got}; publisher wall {wall:.2f} s for {STREAM_S:g} s sim, CPU {100 * cpu / wall:.0f}%; "
                  f"received {rx_rate / 1e3:.1f} kS/s/channel", flush=True)
    finally:
        sup.stop()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
