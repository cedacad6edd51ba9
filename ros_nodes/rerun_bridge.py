"""Rerun bridge: writes the tribodyn dashboard (ros_nodes/dashboard.py) from the live topics.

    python -m tribodyn.ros_nodes.rerun_bridge --ros-args -p output:=recordings/run.rrd [-p spawn_viewer:=true]

Headless by default: an .rrd file with its blueprint (DTE, bearing forces of both gears, Fs/Fr/cm
per pair over the mesh cycle, the Eq. 12 residual per iteration, EHL pressure and film
snapshots). spawn_viewer:=true also opens a live rerun viewer. The file is completed on
SIGINT/SIGTERM.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402,F401
from rclpy.node import Node  # noqa: E402

from tribodyn_msgs.msg import EhlSnapshot, SensorBlock, SolutionSummary  # noqa: E402

from ._common import (LATCHED_READER_QOS, RUN_TOKEN_DESCRIPTION, SNAPSHOT_QOS, Diagnostics, RunFilter, stream_qos,  # noqa: E402
                      check_solution, declare, default_path, node_main, nparray)
from .dashboard import Dashboard  # noqa: E402


def _check_snapshot(m) -> str:
    x, p, h = nparray(m.x_m), nparray(m.pressure_pa), nparray(m.film_m)
    if x.size < 2 or p.shape != x.shape or h.shape != x.shape:
        return f"x_m, pressure_pa, film_m have lengths {x.size}, {p.size}, {h.size} (equal, >= 2)"
    # bounds far beyond any contact (metres, pascals) keep the dashboard's unit scaling finite
    for name, a, limit in (("x_m", x, 1.0), ("pressure_pa", p, 1e12), ("film_m", h, 1.0)):
        if not np.all(np.isfinite(a)):
            return f"{name} holds non-finite values"
        if np.any(np.abs(a) > limit):
            return f"{name} holds values beyond +-{limit:g} (allowed: |value| <= {limit:g})"
    return ""


def _check_block(m) -> str:
    n, x, fs = len(m.channel_names), nparray(m.samples), float(m.sample_rate_hz)
    if n == 0 or x.size == 0 or x.size % n:
        return f"{x.size} samples for {n} channel_names (a whole, non-zero number of rows)"
    if not (1.0 <= fs <= 1e7):                 # the sensor publisher's range (NaN fails too)
        return f"sample_rate_hz = {fs!r} (allowed: [1, 1e7] Hz)"
    if not np.all(np.isfinite(x)):
        return "non-finite samples"
    return ""


def _check_solution(m) -> str:
    why = check_solution(m)
    wm, tau = nparray(m.mesh_force_n), nparray(m.cycle_position)
    if not why and (wm.shape != tau.shape or not np.all(np.isfinite(wm))):
        why = f"mesh_force_n has length {wm.size} or non-finite values (cycle_position {tau.size})"
    return why


CHECKS = {"solution": _check_solution, "snapshot": _check_snapshot, "sensor block": _check_block}


class RerunBridge(Node):
    def __init__(self):
        super().__init__("rerun_bridge", namespace="tribodyn")
        out = declare(self, "output", "", "rerun recording ('' = recordings/tribodyn-<UTC time>.rrd)")
        spawn = declare(self, "spawn_viewer", False, "also open a live rerun viewer")
        self.path = Path(out) if out else default_path("rrd")
        self.dash = Dashboard(self.path, spawn=spawn)
        self.diag = Diagnostics(self)
        self.runs = RunFilter(self.diag, declare(self, "run_token", "", RUN_TOKEN_DESCRIPTION))
        self.create_subscription(SolutionSummary, "solution", self.guard("solution", self.dash.solution), LATCHED_READER_QOS)
        self.create_subscription(EhlSnapshot, "ehl_snapshot", self.guard("snapshot", self.dash.snapshot), SNAPSHOT_QOS)
        stream = stream_qos(declare(self, "stream_reliability", "best_effort", "QoS sensors is read with: "
                                    "best_effort, or reliable (lossless; matches only reliable publishers)"))
        self.create_subscription(SensorBlock, "sensors", self.guard("sensor block", self.dash.sensor_block), stream)
        self.get_logger().info(f"writing the dashboard to {self.path}")

    def guard(self, kind: str, log):
        """A callback that rejects a malformed message with a /diagnostics WARN instead of letting
        it crash the bridge (a restarted bridge would start a new .rrd: the dashboard so far lost)."""
        def cb(msg):
            if not self.runs.accepts(kind, msg.run_id):
                return
            why = CHECKS[kind](msg)
            if not why:
                try:
                    log(msg)
                    return
                except Exception as exc:  # anything rerun refuses
                    why = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
            self.diag.report("warn", f"rejected malformed {kind}: {why}", run_id=getattr(msg, "run_id", ""))
        return cb

    interruptible = False    # short callbacks; a second signal must not tear the .rrd

    def close(self):
        self.runs.close()
        self.dash.close()
        msg = (f"rerun_bridge: wrote {self.path} ({self.dash.solutions} solutions, {self.dash.snapshots} EHL "
               f"snapshots, {self.dash.blocks} sensor blocks)")
        self.get_logger().info(msg)
        print(msg, flush=True)


def main(args=None):
    return node_main(RerunBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
