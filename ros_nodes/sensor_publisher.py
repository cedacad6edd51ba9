"""Sensor publisher: after convergence, streams the periodic steady response as virtual sensors.

    python -m tribodyn.ros_nodes.sensor_publisher --ros-args -p sample_rate_hz:=51200.0

Takes the latched SolutionSummary (`solution`) and streams Fbx, Fby of both bearings and the DTE
(channels fbx1, fby1, fbx2, fby2, dte) at sample_rate_hz, block_size samples a SensorBlock, on
sim time: it is the /clock source (sim time 0 = cycle position 0), and paces the blocks at
real_time_factor (0: as fast as possible). Each block also goes out as a DynamicTransmissionError
message, and every 1/wrench_rate_hz of sim time as geometry_msgs/WrenchStamped per bearing
(frames pinion_bearing, gear_bearing; force.x = Fbx, force.y = Fby, N) for generic tools.
Optional seeded Gaussian measurement noise. Signal between the cycle's positions: periodic linear
interpolation of the converged response. When the stream ends a /diagnostics status "stream
complete" says how many blocks and samples went out.
"""
from __future__ import annotations

import math
import time

import numpy as np

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402,F401
from rclpy.node import Node  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from rclpy.time import Time  # noqa: E402

from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from tribodyn_msgs.msg import DynamicTransmissionError, SensorBlock, SolutionSummary  # noqa: E402

from ._common import (CLOCK_QOS, LATCHED_READER_QOS, RUN_TOKEN_DESCRIPTION, SENSOR_CHANNELS, SENSOR_UNITS,  # noqa: E402
                      Diagnostics, RunFilter, check_solution, declare, farray, nparray, stream_qos)
from ._common import SOLUTION_SIGNALS  # noqa: E402
from ._common import node_main  # noqa: E402

FRAMES = ("pinion_bearing", "gear_bearing")
ACK_TIMEOUT_S = 5.0     # reliable stream: longest wait, at its end, for the readers' acknowledgements


class PeriodicSignals:
    """The converged cycle as a function of sim time: x_c(t) = interp(t fm mod 1), periodic."""

    def __init__(self, msg: SolutionSummary):
        self.fm = float(msg.mesh_frequency_hz)
        self.tau = nparray(msg.cycle_position)
        self.values = np.stack([nparray(getattr(msg, n)) for n in SOLUTION_SIGNALS])
        # one period closed on both sides (tau[-1] - 1 .. tau[0] + 1): every query lies inside
        self._xp = np.concatenate(([self.tau[-1] - 1.0], self.tau, [self.tau[0] + 1.0]))
        self._fp = np.concatenate((self.values[:, -1:], self.values, self.values[:, :1]), axis=1).T.copy()
        self._slope = np.diff(self._fp, axis=0) / np.diff(self._xp)[:, None]

    def at(self, t: np.ndarray) -> np.ndarray:
        """(len(t), 5) samples at sim times t [s] (the same linear interpolation as np.interp with
        period=1, for all channels with one search)."""
        tau = np.mod(t * self.fm, 1.0)
        i = np.searchsorted(self._xp, tau, side="right") - 1
        return self._fp[i] + self._slope[i] * (tau - self._xp[i])[:, None]


class SensorPublisher(Node):
    def __init__(self):
        super().__init__("sensor_publisher", namespace="tribodyn")
        self.rate = declare(self, "sample_rate_hz", 51200.0, "samples per second of sim time, every channel",
                            1.0, 1e7)
        # at most 1 MiB a block (5 channels of float64): a larger message is lost whole when one
        # fragment is (tribodyn up refuses it the same way, commands/up.MAX_BLOCK_BYTES)
        self.block = declare(self, "block_size", 1024, "samples per SensorBlock (a block: at most 1 MiB)", 1, 26214)
        self.duration = declare(self, "duration_s", 2.0, "sim time streamed after convergence [s] (0: until stopped)",
                                0.0, 1e6)
        self.rtf = declare(self, "real_time_factor", 1.0, "sim seconds per wall second (0: as fast as possible)",
                           0.0, 1000.0)
        self.noise_f = declare(self, "noise_std_force_n", 0.0, "Gaussian noise on the bearing forces, std [N]",
                               0.0, 1e6)
        self.noise_d = declare(self, "noise_std_dte_m", 0.0, "Gaussian noise on the DTE, std [m]", 0.0, 1e-2)
        self.seed = declare(self, "noise_seed", 0, "seed of the measurement noise", 0, 2**31 - 1)
        self.wrench_rate = declare(self, "wrench_rate_hz", 500.0, "WrenchStamped per bearing per sim second "
                                   "(0: none)", 0.0, 1e6)
        self.wait_n = declare(self, "wait_for_subscribers", 0, "subscribers of `sensors` to wait for before "
                              "streaming", 0, 100)
        self.wait_s = declare(self, "wait_timeout_s", 10.0, "longest wait for them [s]", 0.0, 3600.0)
        self.stream_unconverged = declare(self, "stream_unconverged", False, "stream a solution that did not "
                                          "converge")
        self.exit_after_stream = declare(self, "exit_after_stream", False, "exit when the stream is complete")
        qos = stream_qos(declare(self, "stream_reliability", "best_effort", "QoS of sensors, dte and the wrenches: "
                                 "best_effort (sensor data) or reliable (lossless, depth 1000)"))
        self.diag = Diagnostics(self)
        self.runs = RunFilter(self.diag, declare(self, "run_token", "", RUN_TOKEN_DESCRIPTION))
        self.pub = self.create_publisher(SensorBlock, "sensors", qos)
        self.dte_pub = self.create_publisher(DynamicTransmissionError, "dte", qos)
        self.wrench_pubs = [self.create_publisher(WrenchStamped, f"bearing{j}/wrench", qos) for j in (1, 2)]
        self.wrench_msgs = [WrenchStamped() for _ in FRAMES]
        for w, frame in zip(self.wrench_msgs, FRAMES):
            w.header.frame_id = frame
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        self.create_subscription(SolutionSummary, "solution", self.on_solution, LATCHED_READER_QOS)
        self.signals = None
        self.run_id = ""
        self.converged, self.error = True, ""
        self.state = "idle"              # idle -> waiting -> streaming -> complete
        self.done = False
        self.exit_code = 0
        self.decim = 0
        self.get_logger().info(f"ready: {self.rate:g} S/s per channel, blocks of {self.block}")

    def on_solution(self, msg: SolutionSummary):
        if msg.run_id == self.run_id or not self.runs.accepts("solution", msg.run_id):
            return
        why = check_solution(msg)
        if why:
            self.diag.report("warn", f"rejected malformed solution: {why}", run_id=msg.run_id)
            return
        if not msg.converged and not self.stream_unconverged:
            self.diag.report("warn", "solution did not converge: not streaming", run_id=msg.run_id, error=msg.error)
            return
        self.signals = PeriodicSignals(msg)
        self.run_id = msg.run_id
        self.converged = bool(msg.converged)
        self.error = msg.error
        self.rng = np.random.default_rng(self.seed)
        self.total = math.inf if self.duration == 0 else int(round(self.duration * self.rate))
        self.sent = 0
        self.seq = 0
        self.decim = 0 if self.wrench_rate == 0 else max(1, int(round(self.rate / self.wrench_rate)))
        self.state = "waiting"
        self.wait_end = time.monotonic() + self.wait_s

    def spin_timeout(self) -> float:
        """How long the main loop may wait for messages: while streaming in real time, until the
        next block is due (500 spins/s of a fixed 2 ms period were most of the node's CPU)."""
        if self.state == "waiting":
            return 0.005
        if self.state != "streaming":
            return 0.05
        if self.rtf <= 0:
            return 0.0
        # step() publishes once int(elapsed * rtf * rate) + block > sent
        t_next = self.wall0 + (self.sent - self.block + 1) / (self.rtf * self.rate)
        return min(0.05, max(0.0, t_next - time.monotonic()))

    def step(self):
        if self.state == "waiting":
            if self.pub.get_subscription_count() < self.wait_n and time.monotonic() < self.wait_end:
                return
            self.state = "streaming"
            self.wall0 = time.monotonic()
            self.cpu0 = time.process_time()
            self.diag.report(*self._honest("stream started"), run_id=self.run_id, sample_rate_hz=self.rate,
                             block_size=self.block, converged=self.converged)
        if self.state != "streaming":
            return
        if self.rtf > 0:
            due = min(self.total, int((time.monotonic() - self.wall0) * self.rtf * self.rate) + self.block)
        else:
            due = min(self.total, self.sent + 8 * self.block)
        while self.sent < due:
            self.publish_block(min(self.block, self.total - self.sent) if self.total != math.inf else self.block)
        if self.sent >= self.total:
            wall = time.monotonic() - self.wall0
            cpu = time.process_time() - self.cpu0
            # reliable: "complete" once every reader acknowledged every block (the suite stops the
            # publisher on that status; best effort returns at once)
            deadline = time.monotonic() + ACK_TIMEOUT_S
            unacked = [p.topic_name for p in (self.pub, self.dte_pub, *self.wrench_pubs)
                       if not p.wait_for_all_acked(Duration(nanoseconds=int(1e9 * max(0.0, deadline - time.monotonic()))))]
            if unacked:
                self.diag.report("warn", f"not acknowledged within {ACK_TIMEOUT_S:g} s on {', '.join(unacked)}",
                                 run_id=self.run_id)
            self.state = "complete"
            self.diag.report(*self._honest("stream complete"), run_id=self.run_id, blocks=self.seq,
                             samples=self.sent, channels=len(SENSOR_CHANNELS), wall_s=f"{wall:.3f}",
                             cpu_s=f"{cpu:.3f}", sample_rate_hz=self.rate, converged=self.converged)
            if self.exit_after_stream:
                self.done = True

    def _honest(self, what: str) -> tuple:
        """(level, message): a stream of a solution that did not converge (stream_unconverged) says
        so on every status, at WARN, never as a plain OK stream."""
        if self.converged:
            return "ok", what
        return "warn", f"{what}: NOT converged ({self.error or 'no reason given'})"

    def close(self):
        self.runs.close()

    def stamp(self, i: int) -> Time:
        return Time(nanoseconds=int(round(i * 1e9 / self.rate)))

    def publish_block(self, n: int):
        i0 = self.sent
        t = (i0 + np.arange(n)) / self.rate
        x = self.signals.at(t)
        if self.noise_f > 0:
            x[:, :4] += self.rng.normal(0.0, self.noise_f, size=(n, 4))
        if self.noise_d > 0:
            x[:, 4] += self.rng.normal(0.0, self.noise_d, size=n)
        stamp = self.stamp(i0).to_msg()
        self.clock_pub.publish(Clock(clock=stamp))
        blk = SensorBlock(run_id=self.run_id, sequence=self.seq, first_sample_index=i0, sample_rate_hz=self.rate,
                          channel_names=list(SENSOR_CHANNELS), channel_units=list(SENSOR_UNITS),
                          samples=farray(x.ravel()))
        blk.header.stamp = stamp
        blk.header.frame_id = "gear_pair"
        self.pub.publish(blk)
        dte = DynamicTransmissionError(run_id=self.run_id, sequence=self.seq, sample_rate_hz=self.rate,
                                       dte_m=farray(x[:, 4]))
        dte.header.stamp = stamp
        dte.header.frame_id = "gear_pair"
        self.dte_pub.publish(dte)
        if self.decim:
            first = (-i0) % self.decim
            ks = np.arange(first, n, self.decim)
            ns = np.round((i0 + ks) * 1e9 / self.rate).astype(np.int64)     # = stamp(i0 + k)
            forces = x[ks, :4].tolist()
            # one message a bearing, refilled: rclpy serializes at publish
            for sec, nsec, f in zip((ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist(), forces):
                for j, (pub, w) in enumerate(zip(self.wrench_pubs, self.wrench_msgs)):
                    w.header.stamp.sec = sec
                    w.header.stamp.nanosec = nsec
                    w.wrench.force.x = f[2 * j]
                    w.wrench.force.y = f[2 * j + 1]
                    pub.publish(w)
        self.sent += n
        self.seq += 1


def main(args=None):
    return node_main(SensorPublisher, args, period=0.002)


if __name__ == "__main__":
    raise SystemExit(main())
