"""Rerun bridge: writes the tribodyn dashboard (ros_nodes/dashboard.py) from the live topics.

    python -m tribodyn.ros_nodes.rerun_bridge --ros-args -p output:=recordings/run.rrd [-p spawn_viewer:=true]

Headless by default: an .rrd file with its blueprint (DTE, bearing forces of both gears, Fs/Fr/cm
per pair over the mesh cycle, the Eq. 12 residual per iteration, EHL pressure and film
snapshots). spawn_viewer:=true also opens a live rerun viewer. The file is completed on
SIGINT/SIGTERM.
"""
from __future__ import annotations

from pathlib import Path

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402,F401
from rclpy.node import Node  # noqa: E402

from tribodyn_msgs.msg import EhlSnapshot, SensorBlock, SolutionSummary  # noqa: E402

from ._common import LATCHED_QOS, SNAPSHOT_QOS, STREAM_QOS, declare, node_main  # noqa: E402
from .dashboard import Dashboard  # noqa: E402
from .recorder import default_path  # noqa: E402


class RerunBridge(Node):
    def __init__(self):
        super().__init__("rerun_bridge", namespace="tribodyn")
        out = declare(self, "output", "", "rerun recording ('' = recordings/tribodyn-<UTC time>.rrd)")
        spawn = declare(self, "spawn_viewer", False, "also open a live rerun viewer")
        self.path = Path(out) if out else default_path("rrd")
        self.dash = Dashboard(self.path, spawn=spawn)
        self.create_subscription(SolutionSummary, "solution", self.dash.solution, LATCHED_QOS)
        self.create_subscription(EhlSnapshot, "ehl_snapshot", self.dash.snapshot, SNAPSHOT_QOS)
        self.create_subscription(SensorBlock, "sensors", self.dash.sensor_block, STREAM_QOS)
        self.get_logger().info(f"writing the dashboard to {self.path}")

    def close(self):
        self.dash.close()
        msg = (f"rerun_bridge: wrote {self.path} ({self.dash.solutions} solutions, {self.dash.snapshots} EHL "
               f"snapshots, {self.dash.blocks} sensor blocks)")
        self.get_logger().info(msg)
        print(msg, flush=True)


def main(args=None):
    return node_main(RerunBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
