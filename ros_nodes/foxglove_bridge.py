"""Foxglove bridge: serves the suite's topics over the Foxglove WebSocket protocol (foxglove-sdk).

    python -m tribodyn.ros_nodes.foxglove_bridge --ros-args -p port:=8765

Open ws://127.0.0.1:8765 in Foxglove (Open connection -> Foxglove WebSocket) and import the
layout docs/foxglove-layout.json. Every topic the recorder records (bearing wrenches, DTE, sensor
blocks, the solution summary, EHL snapshots, the exchange, /clock, /diagnostics) is a channel
with its ROS 2 schema (`ros2msg`, the concatenated definition the MCAP recording carries) and its
CDR payloads forwarded byte for byte, so a client decodes them exactly as it decodes the
recording. One derived channel, /tribodyn/foxglove/residual (JSON with a JSON schema), carries the
Eq. 12 residual per iteration (and its log10, for a plot) from the dynamics node's statuses.

A ROS topic is subscribed only while a client subscribes to its channel (as ROS's
foxglove_bridge does): without a client the bridge costs nothing. Those subscriptions live on a
reader node that no executor spins; the bridge takes their queued messages every POLL_S. The
stream topics are read best effort whatever their publisher offers, so a Foxglove client never
paces the suite. With run_token (tribodyn up sets it) another run's messages are not served. The server
(foxglove-sdk, its own threads) keeps at most message_backlog messages per client: a client that
stalls loses its oldest ones, one that disconnects is dropped; the node and the suite go on.
Listens on 127.0.0.1 only; a port in use is a bad parameter (one line, exit 2).
"""
from __future__ import annotations

import math
import queue
import struct

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

import foxglove  # noqa: E402
import rclpy  # noqa: E402,F401
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from ._common import (LATCHED_QOS, LATCHED_READER_QOS, RUN_TOKEN_DESCRIPTION, STREAM_QOS, TOPICS,  # noqa: E402
                      Diagnostics, RunFilter, declare, message_class, node_main)
from .msgdefs import full_definition  # noqa: E402

HOST = "127.0.0.1"
LOOPBACK_NAMES = ("127.0.0.1", "localhost")
RESIDUAL_TOPIC = "/tribodyn/foxglove/residual"
POLL_S = 0.02           # the bridged topics' polling period: a viewer's latency, ~50 spins/s
READER_DEPTH = 256      # a poll's worth of the stream (~25 messages) many times over
RESIDUAL_SCHEMA = {
    "title": "tribodyn.Residual",
    "description": "Eq. 12 residual sum|Wm^k - Wm^(k-1)| / sum|Wm^k| after coupling iteration k",
    "type": "object",
    "properties": {
        "run_id": {"type": "string"},
        "iteration": {"type": "integer", "minimum": 1},
        "residual": {"type": "number"},
        "log10_residual": {"type": "number"},
    },
    "required": ["run_id", "iteration", "residual", "log10_residual"],
}


def check_host(host: str) -> str:
    """The only address the server may listen on (loopback); anything else is refused."""
    if host not in LOOPBACK_NAMES:
        from tribodyn.core.errors import InputError
        raise InputError("host", host, "127.0.0.1 (the Foxglove server listens on loopback only)")
    return HOST


def start_server(port: int, name: str, context, listener=None, backlog: int = 1024):
    """foxglove.start_server on 127.0.0.1; a port in use becomes an InputError (one line, exit 2)."""
    try:
        return foxglove.start_server(name=name, host=HOST, port=int(port), context=context, server_listener=listener,
                                     message_backlog_size=int(backlog))
    except RuntimeError as exc:
        from tribodyn.core.errors import InputError
        why = "in use" if "in use" in str(exc) else str(exc).rsplit(": ", 1)[-1]
        raise InputError("port", int(port), "a free TCP port on 127.0.0.1", why) from None


def stop_server(server, timeout_s: float = 1.0) -> bool:
    """Stop the server, waiting at most timeout_s: foxglove-sdk's stop() waits for every client's
    close handshake, which a stalled client never completes (measured: still blocked after 15 s),
    so it runs on a daemon thread and the process exits anyway. True if it finished."""
    import threading
    t = threading.Thread(target=server.stop, daemon=True, name="foxglove-stop")
    t.start()
    t.join(timeout_s)
    return not t.is_alive()


def ros_channel(topic: str, type_name: str, context):
    """A Foxglove channel carrying a ROS 2 topic's CDR messages under its ros2msg schema."""
    schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=full_definition(type_name).encode())
    return foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=context)


def cdr_run_id(data: bytes) -> str:
    """run_id of a CDR message whose first fields are std_msgs/Header header, string run_id (every
    tribodyn message that has one), read from the bytes without decoding the rest."""
    n = struct.unpack_from("<I", data, 12)[0]          # 4 encapsulation + stamp sec, nanosec; frame_id
    off = 16 + n
    off += (-off) % 4                                 # CDR alignment from the start of the body (byte 4)
    m = struct.unpack_from("<I", data, off)[0]
    return bytes(data[off + 4:off + 3 + m]).decode("utf-8", "replace")


def residual_record(arr: DiagnosticArray) -> list[dict]:
    """The dynamics node's per-iteration statuses ('iteration k: residual r') as residual records."""
    out = []
    for st in arr.status:
        if not st.name.endswith("/dynamics"):
            continue
        kv = {v.key: v.value for v in st.values}
        if "iteration" not in kv or "residual" not in kv:
            continue
        try:
            k, r = int(kv["iteration"]), float(kv["residual"])
        except ValueError:
            continue
        if k < 1 or not math.isfinite(r):
            continue
        out.append({"run_id": kv.get("run_id", ""), "iteration": k, "residual": r,
                    "log10_residual": math.log10(r) if r > 0 else -300.0})
    return out


def residuals_from_cdr(data: bytes) -> list[dict]:
    """residual_record of a CDR DiagnosticArray; [] for a malformed one (it must not stop a server)."""
    try:
        return residual_record(deserialize_message(bytes(data), DiagnosticArray))
    except Exception:
        return []


class _Listener(foxglove.ServerListener):
    """Runs on the server's thread: only queues the events; the node acts on them in step()."""

    def __init__(self, events: queue.SimpleQueue):
        self.events = events

    def on_subscribe(self, client, channel):
        self.events.put((+1, channel.topic))

    def on_unsubscribe(self, client, channel):
        self.events.put((-1, channel.topic))


class FoxgloveBridge(Node):
    def __init__(self):
        super().__init__("foxglove_bridge", namespace="tribodyn")
        port = declare(self, "port", 8765, "TCP port of the Foxglove WebSocket server on 127.0.0.1 (0: any free "
                       "port, reported in /diagnostics)", 0, 65535)
        host = check_host(declare(self, "host", HOST, "address to listen on: 127.0.0.1 only (loopback)"))
        backlog = declare(self, "message_backlog", 1024, "messages kept per client before its oldest are dropped",
                          16, 1_000_000)
        topics = declare(self, "topics", [""], "topics to serve ('' = every tribodyn topic, /clock, /diagnostics)")
        token = declare(self, "run_token", "", RUN_TOKEN_DESCRIPTION + "; messages without a run_id are all served")
        wanted = [t for t in topics if t] or list(TOPICS)
        unknown = [t for t in wanted if t not in TOPICS]
        if unknown:
            from tribodyn.core.errors import InputError
            raise InputError("topics", unknown[0], "topics of the suite: " + ", ".join(TOPICS))
        self.diag = Diagnostics(self)
        self.runs = RunFilter(self.diag, token)
        self.fox_context = foxglove.Context()
        self.channels = {t: ros_channel(t, TOPICS[t][0], self.fox_context) for t in wanted}
        self.residual = None
        if "/diagnostics" in self.channels:
            self.residual = foxglove.Channel(RESIDUAL_TOPIC, schema=RESIDUAL_SCHEMA, message_encoding="json",
                                             context=self.fox_context)
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.fox_clients: dict[str, int] = {}          # channel topic -> subscribed clients
        self.subs: dict[str, tuple] = {}           # ROS topic -> (its subscription, handler)
        self.reader = rclpy.create_node("foxglove_bridge_reader", namespace="tribodyn", enable_rosout=False,
                                        start_parameter_services=False)    # never spun: polled in step()
        self.forwarded = 0
        self.server = start_server(port, "tribodyn", self.fox_context, _Listener(self.events), backlog)
        self.port = int(self.server.port)
        self.url = f"ws://{host}:{self.port}"
        self.diag.report("ok", f"serving {len(self.channels)} topics on {self.url}", port=self.port,
                         topics=len(self.channels))

    # -- subscriptions follow the clients' -----------------------------------------------------
    def _sources(self, channel_topic: str) -> list[str]:
        return ["/diagnostics"] if channel_topic == RESIDUAL_TOPIC else [channel_topic]

    def step(self):
        self._drain()
        changed = set()
        while True:
            try:
                delta, topic = self.events.get_nowait()
            except queue.Empty:
                break
            self.fox_clients[topic] = max(0, self.fox_clients.get(topic, 0) + delta)
            changed.update(self._sources(topic))
        for ros_topic in changed:
            wanted = any(self.fox_clients.get(c, 0) > 0 and ros_topic in self._sources(c)
                         for c in (*self.channels, RESIDUAL_TOPIC))
            if wanted and ros_topic not in self.subs:
                self.subs[ros_topic] = self._subscribe(ros_topic)
            elif not wanted and ros_topic in self.subs:
                self.reader.destroy_subscription(self.subs.pop(ros_topic)[0])

    def spin_timeout(self) -> float:
        """The main loop's wait: the bridged topics are polled every POLL_S (their messages wait in
        the reader's queues), the node's own callbacks need no more."""
        return POLL_S if self.subs else 0.05

    def _drain(self, limit: int = 10_000):
        """Take every message queued on the bridged subscriptions. They live on a reader node no
        executor spins: the executor runs one callback a spin, and a spin costs ~0.2 ms here, so
        at the default stream (~1150 messages/s) spinning per message took 23-34 % of a core."""
        for sub, handler in self.subs.values():
            with sub.handle:
                for _ in range(limit):
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is None:
                        break
                    handler(taken[0])

    def _subscribe(self, topic: str):
        type_name, qos = TOPICS[topic]
        if qos is STREAM_QOS:
            # best effort even when the publisher offers reliable: the bridge never paces the stream
            qos = QoSProfile(history=qos.history, depth=qos.depth, reliability=ReliabilityPolicy.BEST_EFFORT,
                             durability=qos.durability)
        elif qos is LATCHED_QOS:
            qos = LATCHED_READER_QOS
        ch = self.channels[topic]
        if topic == "/diagnostics" and self.residual is not None:
            handler = self._on_diagnostics
        else:
            def handler(data, ch=ch):
                ch.log(data)
                self.forwarded += 1
        cls = message_class(type_name)
        fields = list(cls.get_fields_and_field_types())
        if self.runs.token and "run_id" in fields:
            run_id = cdr_run_id if fields[:2] == ["header", "run_id"] else (
                lambda data: deserialize_message(bytes(data), cls).run_id)
            forward = handler

            def handler(data, forward=forward, topic=topic):     # another run's message is not served
                if self.runs.accepts(topic, run_id(data)):
                    forward(data)
        qos = QoSProfile(history=qos.history, depth=max(qos.depth, READER_DEPTH), reliability=qos.reliability,
                         durability=qos.durability)
        return self.reader.create_subscription(message_class(type_name), topic, handler, qos, raw=True), handler

    def _on_diagnostics(self, data):
        if self.fox_clients.get("/diagnostics", 0) > 0:
            self.channels["/diagnostics"].log(data)
        self.forwarded += 1
        if self.fox_clients.get(RESIDUAL_TOPIC, 0) > 0:
            for rec in residuals_from_cdr(data):
                self.residual.log(rec)

    def close(self):
        self.runs.close()
        self.reader.destroy_node()
        stopped = stop_server(self.server)
        msg = (f"foxglove_bridge: forwarded {self.forwarded} messages on {self.url}"
               + ("" if stopped else " (a client that stopped reading was left behind)"))
        self.get_logger().info(msg)
        print(msg, flush=True)


def main(args=None):
    return node_main(FoxgloveBridge, args)


if __name__ == "__main__":
    raise SystemExit(main())
