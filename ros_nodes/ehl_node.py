"""EHL node: serves the iteration exchange. EngagementRequest -> ehl_step(cfg, kin) -> EngagementReply.

    python -m tribodyn.ros_nodes.ehl_node --ros-args -r __ns:=/tribodyn [--params-file FILE]

Stateless apart from a reply cache and the run's last engagement (a warm start, which changes only
the Newton iterations): the configuration travels in each request (config_json, checked against
config_digest), and so does a rough run's EHL grid and time steps (discretization, the last reply's),
so an EHL node restarted mid-run solves the engagement the one before it would have solved. Rejected with a /diagnostics status (and not answered):
malformed requests (bad digest, unequal/non-finite arrays, a PairKinematics that does not
validate), stale ones (an iteration older than the newest seen for that run) and duplicates of
an already answered (run, iteration, attempt). A re-request (same run and iteration, a new
attempt: the dynamics node did not get the reply) is answered from the cache, not re-solved.
"""
from __future__ import annotations

import hashlib
import json
import threading
import time

import numpy as np

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402,F401
from rclpy.node import Node  # noqa: E402

from tribodyn_msgs.msg import EhlSnapshot, EngagementReply, EngagementRequest  # noqa: E402

from tribodyn.core.config import config_from_dict  # noqa: E402
from tribodyn.core.ehl import EngagementDiscretization, options_key  # noqa: E402
from tribodyn.core.errors import InputError  # noqa: E402
from tribodyn.core.exchange import PairKinematics  # noqa: E402

from ._common import (EXCHANGE_QOS, SNAPSHOT_QOS, Diagnostics, coupling_module, declare, farray,  # noqa: E402
                      node_main, nparray)

KIN_ARRAYS = ("load_n", "r1_m", "r2_m", "u1_m_s", "u2_m_s", "u1_kinematic_m_s", "u2_kinematic_m_s")


def digest(config_json: str) -> str:
    return hashlib.sha256(config_json.encode()).hexdigest()


def kinematics_from_request(msg) -> PairKinematics:
    """The PairKinematics a request carries (InputError if malformed)."""
    s = nparray(msg.engagement_position)
    arrays = {k: nparray(getattr(msg, k)) for k in KIN_ARRAYS}
    for k, a in arrays.items():
        if a.shape != s.shape:
            raise InputError(k, f"length {a.shape[0]}", f"length {s.shape[0]} (engagement_position)")
    return PairKinematics(engagement_position=s, mesh_frequency_hz=float(msg.mesh_frequency_hz),
                          face_width_m=float(msg.face_width_m), **arrays)


def discretization_from_request(msg, cfg) -> EngagementDiscretization | None:
    """The EngagementDiscretization a request carries (None: grid_points 0), InputError if malformed.
    Its options key is the request's configuration's: one run keeps one configuration."""
    d = msg.discretization
    if d.grid_points == 0:
        return None
    name = "engagement_request.discretization."
    if d.grid_points < 3:
        raise InputError(name + "grid_points", d.grid_points, "0 (none) or >= 3")
    if d.steps < 1:
        raise InputError(name + "steps", d.steps, ">= 1")
    if not (np.isfinite(d.amax_m) and d.amax_m > 0.0):
        raise InputError(name + "amax_m", d.amax_m, "finite and > 0 m")
    if not (np.isfinite(d.t_start_s) and np.isfinite(d.t_end_s) and d.t_end_s > d.t_start_s):
        raise InputError(name + "t_end_s", d.t_end_s, f"finite and > t_start_s = {d.t_start_s!r} s")
    return EngagementDiscretization(float(d.amax_m), int(d.grid_points), int(d.steps), float(d.t_start_s),
                                    float(d.t_end_s), bool(d.rough), options_key(cfg.ehl))


def fill_discretization(field, disc: EngagementDiscretization | None):
    """An EhlDiscretization message field from an EngagementDiscretization (None: grid_points 0)."""
    if disc is None:
        field.grid_points = 0
        return field
    field.amax_m, field.grid_points, field.steps = float(disc.amax_m), int(disc.grid_points), int(disc.steps)
    field.t_start_s, field.t_end_s, field.rough = float(disc.t_start_s), float(disc.t_end_s), bool(disc.rough)
    return field


def fill_reply(reply, eng, lub, elapsed_s: float):
    """EngagementReply fields from (EngagementResult, PairLubrication)."""
    reply.engagement_position = farray(lub.engagement_position)
    reply.mesh_damping_ns_per_m = farray(lub.mesh_damping_ns_per_m)
    reply.sliding_friction_n = farray(lub.sliding_friction_n)
    reply.rolling_friction_n = farray(lub.rolling_friction_n)
    reply.ehl_engagement_position = farray(eng.engagement_position)
    reply.f1_n = farray(eng.f1_n)
    reply.f2_n = farray(eng.f2_n)
    d = reply.diagnostics
    for name in ("h_min_m", "h_central_m", "p_max_pa", "asperity_load_fraction", "load_balance_error"):
        v = getattr(eng, name, None)
        setattr(d, name, farray(v if v is not None else np.zeros(0)))
    d.in_contact = [bool(b) for b in np.asarray(getattr(eng, "in_contact", np.zeros(0, bool)), bool)]
    d.grid_points = int(getattr(eng, "grid_points", 0))
    d.dx_m = float(getattr(eng, "dx_m", 0.0))
    d.dt_s = float(getattr(eng, "dt_s", 0.0))
    d.solve_time_s = float(elapsed_s)
    d.friction_form = str(getattr(eng, "friction_form", ""))
    d.notes = "; ".join(str(n) for n in getattr(eng, "notes", ()) or ())
    fill_discretization(reply.discretization, getattr(eng, "discretization", None))
    return reply


class EhlNode(Node):
    def __init__(self):
        super().__init__("ehl", namespace="tribodyn")
        self.snapshots = declare(self, "snapshots", 5, "pressure/film snapshots published per engagement (0: none)",
                                 0, 100)
        self.cache_size = declare(self, "reply_cache", 4, "replies kept for re-requests", 1, 1000)
        self.heartbeat_s = declare(self, "heartbeat_period_s", 2.0, "period of the STATUS_IN_PROGRESS replies while "
                                   "solving [s] (0: none)", 0.0, 3600.0)
        # a reply published before a subscriber's reader is matched is lost to it (volatile QoS):
        # measured, CI under load, the recorder missed iteration 1's reply although the dynamics
        # node had seen it on engagement_request (discovery is per pair of participants)
        self.wait_reply_n = declare(self, "wait_for_reply_subscribers", 1, "subscribers of engagement_reply to "
                                    "wait for before the first reply (the dynamics node, + the recorder)", 0, 100)
        self.wait_reply_s = declare(self, "wait_timeout_s", 10.0, "longest wait for them [s]", 0.0, 3600.0)
        self.reply_wait_done = False   # once: a reader that is gone later must not hold up every reply
        self.coupling = coupling_module()
        self.diag = Diagnostics(self)
        self.pub = self.create_publisher(EngagementReply, "engagement_reply", EXCHANGE_QOS)
        self.snap_pub = self.create_publisher(EhlSnapshot, "ehl_snapshot", SNAPSHOT_QOS)
        self.sub = self.create_subscription(EngagementRequest, "engagement_request", self.on_request, EXCHANGE_QOS)
        self.configs: dict[str, object] = {}          # digest -> Config
        self.newest: dict[str, int] = {}              # run_id -> newest iteration seen
        self.answered: dict[tuple, set] = {}          # (run_id, iteration) -> attempts answered
        self.replies: dict[tuple, EngagementReply] = {}
        self.solved = 0
        self.warm = None    # (run_id, EngagementResult): the last engagement solved, a warm start for the run's next
        self.get_logger().info("ready: serving engagement_request")

    # -- validation ----------------------------------------------------------------------------
    def _config(self, msg):
        if digest(msg.config_json) != msg.config_digest:
            raise InputError("config_digest", msg.config_digest[:12], "sha256 of config_json")
        cfg = self.configs.get(msg.config_digest)
        if cfg is None:
            cfg = config_from_dict(json.loads(msg.config_json), source="engagement_request.config_json")
            self.configs = {msg.config_digest: cfg}       # one run at a time: keep the newest only
        return cfg

    def _wait_for_reply_subscribers(self, ident):
        """Before the node's first reply: bounded wait until engagement_reply has
        wait_for_reply_subscribers matched readers (the count comes from the DDS layer: no spinning)."""
        if self.reply_wait_done:
            return
        self.reply_wait_done = True
        t_end = time.monotonic() + self.wait_reply_s
        while self.pub.get_subscription_count() < self.wait_reply_n and time.monotonic() < t_end:
            time.sleep(0.02)
        got = self.pub.get_subscription_count()
        if got < self.wait_reply_n:
            self.diag.report("warn", f"only {got} of {self.wait_reply_n} subscribers on engagement_reply; "
                             "replying anyway", **ident)

    def on_request(self, msg: EngagementRequest):
        key = (msg.run_id, int(msg.iteration))
        ident = dict(run_id=msg.run_id, iteration=msg.iteration, attempt=msg.attempt)
        if not msg.run_id or msg.iteration < 1:
            self.diag.report("warn", "rejected malformed request: empty run_id or iteration < 1", **ident)
            return
        newest = self.newest.get(msg.run_id, 0)
        if msg.iteration < newest:
            self.diag.report("warn", f"rejected stale request (newest iteration {newest})", **ident)
            return
        if key in self.replies:
            if msg.attempt in self.answered[key]:
                self.diag.report("warn", "rejected duplicate request", **ident)
                return
            # a re-request: the reply was lost or late; answer again from the cache
            self.answered[key].add(msg.attempt)
            reply = self.replies[key]
            reply.attempt = msg.attempt
            reply.header.stamp = self.get_clock().now().to_msg()
            self.pub.publish(reply)
            self.diag.report("ok", "re-request answered from cache", **ident)
            return
        try:
            cfg = self._config(msg)
            kin = kinematics_from_request(msg)
            disc = discretization_from_request(msg, cfg)
        except (InputError, ValueError, TypeError) as exc:
            self.diag.report("warn", f"rejected malformed request: {exc}", **ident)
            return
        self.newest[msg.run_id] = int(msg.iteration)
        if len(self.newest) > 16:
            self.newest = {msg.run_id: int(msg.iteration)}
        reply = EngagementReply(run_id=msg.run_id, iteration=msg.iteration, attempt=msg.attempt,
                                config_digest=msg.config_digest)
        t0 = time.perf_counter()
        state = {"progress": 0.0}

        def progress(step, n_steps):
            state["progress"] = float(step) / max(1, n_steps)

        stop = threading.Event()

        def heartbeat():
            # STATUS_IN_PROGRESS while solving (a thread: also during the solver's set-up), so the
            # dynamics node extends its reply deadline instead of re-requesting
            while not stop.wait(self.heartbeat_s):
                hb = EngagementReply(run_id=msg.run_id, iteration=msg.iteration, attempt=msg.attempt,
                                     config_digest=msg.config_digest, status=EngagementReply.STATUS_IN_PROGRESS,
                                     progress=state["progress"])
                hb.header.stamp = self.get_clock().now().to_msg()
                self.pub.publish(hb)

        beat = threading.Thread(target=heartbeat, daemon=True) if self.heartbeat_s > 0 else None
        if beat is not None:
            beat.start()
        try:
            # the run's previous engagement warm-starts this one (as solve_coupled does in process); the
            # grid and time steps come with the request, so a restarted node keeps them too
            prev = self.warm[1] if self.warm is not None and self.warm[0] == msg.run_id else None
            eng, lub = self.coupling.ehl_step(cfg, kin, snapshots=self.snapshots, progress=progress, previous=prev,
                                              discretization=disc)
            self.warm = (msg.run_id, eng)
            fill_reply(reply, eng, lub, time.perf_counter() - t0)
            reply.status = EngagementReply.STATUS_OK
        except Exception as exc:  # the solver's failure goes back to the run owner, in one line
            reply.status = EngagementReply.STATUS_ERROR
            reply.error = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
            reply.engagement_position = farray(kin.engagement_position)
            eng = None
            self.diag.report("error", f"EHL step failed: {reply.error}", **ident)
        finally:
            stop.set()
            if beat is not None:
                beat.join()
        self._wait_for_reply_subscribers(ident)
        reply.header.stamp = self.get_clock().now().to_msg()
        self.pub.publish(reply)
        self.solved += 1
        self.replies[key] = reply
        self.answered[key] = {msg.attempt}
        while len(self.replies) > self.cache_size:
            old = next(iter(self.replies))
            self.replies.pop(old)
            self.answered.pop(old, None)
        if eng is not None:
            self.get_logger().info(f"run {msg.run_id} iteration {msg.iteration}: EHL solved in "
                                   f"{reply.diagnostics.solve_time_s:.2f} s")
            self._publish_snapshots(msg, eng, kin)

    def _publish_snapshots(self, msg, eng, kin):
        steps = np.asarray(getattr(eng, "snapshot_steps", np.zeros(0)), int)
        if steps.size == 0:
            return
        p_all, h_all = np.asarray(eng.snapshot_p_pa), np.asarray(eng.snapshot_h_m)
        s_eng = np.asarray(eng.engagement_position)
        x = farray(eng.x_m)
        for i, k in enumerate(steps):
            s = float(s_eng[k]) if 0 <= k < s_eng.size else float("nan")
            snap = EhlSnapshot(run_id=msg.run_id, iteration=msg.iteration, engagement_position=s,
                               load_n=float(np.interp(s, kin.engagement_position, kin.load_n)),
                               x_m=x, pressure_pa=farray(p_all[i]), film_m=farray(h_all[i]))
            snap.header.stamp = self.get_clock().now().to_msg()
            self.snap_pub.publish(snap)


def main(args=None):
    return node_main(EhlNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
