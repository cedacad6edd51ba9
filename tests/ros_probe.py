"""A tiny publisher / subscriber for the interface tests (run as a script, with sys.executable).

    python tests/ros_probe.py pub TOPIC SECONDS       publish EngagementRequest at 20 Hz
    python tests/ros_probe.py sub TOPIC TIMEOUT       print the first message received as JSON
"""
import json
import sys
import time

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy  # noqa: E402
from tribodyn_msgs.msg import EngagementRequest  # noqa: E402

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)


def pub(topic, seconds):
    rclpy.init()
    node = rclpy.create_node("probe_pub")
    p = node.create_publisher(EngagementRequest, topic, QOS)
    msg = EngagementRequest(run_id="probe", iteration=7, config_digest="abc", mesh_frequency_hz=3000.0,
                            face_width_m=0.02, engagement_position=[0.0, 0.5, 1.0], load_n=[1.0, 2.0, 3.0])
    t_end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < t_end:
        msg.header.stamp = node.get_clock().now().to_msg()
        p.publish(msg)
        n += 1
        time.sleep(0.05)
    print(json.dumps({"published": n}), flush=True)
    node.destroy_node()
    rclpy.shutdown()


def sub(topic, timeout):
    rclpy.init()
    node = rclpy.create_node("probe_sub")
    got = []
    node.create_subscription(EngagementRequest, topic, got.append, QOS)
    t_end = time.monotonic() + timeout
    while not got and time.monotonic() < t_end:
        rclpy.spin_once(node, timeout_sec=0.05)
    if got:
        m = got[0]
        print(json.dumps({"run_id": m.run_id, "iteration": m.iteration, "config_digest": m.config_digest,
                          "mesh_frequency_hz": m.mesh_frequency_hz, "engagement_position": list(m.engagement_position),
                          "load_n": list(m.load_n)}), flush=True)
    else:
        print(json.dumps({"timeout": True}), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if got else 1


if __name__ == "__main__":
    mode, topic, sec = sys.argv[1], sys.argv[2], float(sys.argv[3])
    raise SystemExit(pub(topic, sec) if mode == "pub" else sub(topic, sec))
