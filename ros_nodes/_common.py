"""Shared plumbing of the tribodyn nodes: topics and their QoS, parameter declaration with
descriptors and ranges, fast array conversion, /diagnostics, and a signal-safe main loop.

Topics (all nodes live in the namespace /tribodyn; relative names resolve there):

=========================  ==========================================  ===========================
topic                      type                                        QoS
=========================  ==========================================  ===========================
engagement_request         tribodyn_msgs/EngagementRequest             EXCHANGE: reliable, keep
engagement_reply           tribodyn_msgs/EngagementReply               last 16, volatile (one a
                                                                       iteration; seq. + retry)
ehl_snapshot               tribodyn_msgs/EhlSnapshot                   reliable, keep last 64, transient local
solution                   tribodyn_msgs/SolutionSummary               LATCHED: reliable,
                                                                       transient local, depth 1
sensors                    tribodyn_msgs/SensorBlock                   STREAM: sensor data (best
dte                        tribodyn_msgs/DynamicTransmissionError      effort, volatile), depth 64
bearing1/wrench            geometry_msgs/WrenchStamped (pinion_bearing)
bearing2/wrench            geometry_msgs/WrenchStamped (gear_bearing)
/clock                     rosgraph_msgs/Clock                         reliable, keep last 1
/diagnostics               diagnostic_msgs/DiagnosticArray             reliable, keep last 64
=========================  ==========================================  ===========================
"""
from __future__ import annotations

import array
import datetime
import importlib
import os
import signal
import sys
from pathlib import Path

import numpy as np

from tribodyn.ros_env import SUPERVISOR_PID_ENV, apply_loopback_env

apply_loopback_env()

import rclpy  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,  # noqa: E402
                       qos_profile_sensor_data)
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402

NAMESPACE = "/tribodyn"

EXCHANGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=16, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
# transient-local: a rerun bridge or recorder matched after the first engagement still gets its
# snapshots (measured: fresh-clone CI .rrd files without /ehl/pressure, /ehl/film with volatile QoS)
SNAPSHOT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# a reader of a latched topic: the writer keeps its last message for late joiners, the reader a queue
# of 16, so that other runs' messages arriving before the executor takes this run's own cannot evict
# it (a depth-1 reader lost its run's solution under a stream of forged ones on a loaded machine)
LATCHED_READER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=16, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.TRANSIENT_LOCAL)
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=qos_profile_sensor_data.reliability,
                        durability=qos_profile_sensor_data.durability)
# stream_reliability:=reliable (sensor publisher and recorder): a lossless stream, paced by the
# readers' acknowledgements; a deep history so a reader that stalls briefly loses nothing
RELIABLE_STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                                 durability=DurabilityPolicy.VOLATILE)
STREAM_RELIABILITY = {"best_effort": STREAM_QOS, "reliable": RELIABLE_STREAM_QOS}
CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
# transient-local: a reader matched late (discovery under load, a recorder restarted) still gets each
# node's last 64 statuses; volatile readers (rqt, the aggregator) stay compatible
DIAG_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)

# topic (absolute) -> (type "pkg/msg/Type", QoS). The recorder and replay use this table.
TOPICS = {
    f"{NAMESPACE}/engagement_request": ("tribodyn_msgs/msg/EngagementRequest", EXCHANGE_QOS),
    f"{NAMESPACE}/engagement_reply": ("tribodyn_msgs/msg/EngagementReply", EXCHANGE_QOS),
    f"{NAMESPACE}/ehl_snapshot": ("tribodyn_msgs/msg/EhlSnapshot", SNAPSHOT_QOS),
    f"{NAMESPACE}/solution": ("tribodyn_msgs/msg/SolutionSummary", LATCHED_QOS),
    f"{NAMESPACE}/sensors": ("tribodyn_msgs/msg/SensorBlock", STREAM_QOS),
    f"{NAMESPACE}/dte": ("tribodyn_msgs/msg/DynamicTransmissionError", STREAM_QOS),
    f"{NAMESPACE}/bearing1/wrench": ("geometry_msgs/msg/WrenchStamped", STREAM_QOS),
    f"{NAMESPACE}/bearing2/wrench": ("geometry_msgs/msg/WrenchStamped", STREAM_QOS),
    "/clock": ("rosgraph_msgs/msg/Clock", CLOCK_QOS),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", DIAG_QOS),
}

SENSOR_CHANNELS = ("fbx1", "fby1", "fbx2", "fby2", "dte")
SENSOR_UNITS = ("N", "N", "N", "N", "m")


def default_path(ext: str) -> Path:
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    return Path("recordings") / f"tribodyn-{stamp}.{ext}"


def message_class(type_name: str):
    """'pkg/msg/Type' (or 'pkg/Type') -> the rclpy message class."""
    parts = type_name.split("/")
    pkg, name = parts[0], parts[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def farray(a) -> array.array:
    """numpy/sequence -> array.array('d') without a Python loop (what rclpy stores float64[] as)."""
    out = array.array("d")
    out.frombytes(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return out


def nparray(a) -> np.ndarray:
    """A float64[] field (array.array, list or numpy) -> a float64 numpy array (copy)."""
    if isinstance(a, array.array):
        return np.frombuffer(a, dtype=np.float64).copy() if a.typecode == "d" else np.asarray(a, dtype=float)
    return np.asarray(a, dtype=float)


def coupling_module(name: str | None = None):
    """The core coupling API the nodes adapt (tribodyn.core.coupling; a test may substitute a
    module with the same four functions through TRIBODYN_COUPLING_MODULE)."""
    return importlib.import_module(name or os.environ.get("TRIBODYN_COUPLING_MODULE", "tribodyn.core.coupling"))


# ---------------------------------------------------------------------------------------------
# validation of received messages

SOLUTION_SIGNALS = ("fbx1_n", "fby1_n", "fbx2_n", "fby2_n", "dte_m")


SIGNAL_LIMIT = 1e30   # far beyond any force [N] or DTE [m]; keeps the stream's arithmetic finite


def check_solution(msg) -> str:
    """'' if a SolutionSummary's periodic response is usable (streamed, plotted), else why not:
    a malformed one must neither crash a node nor go out as samples."""
    fm = float(msg.mesh_frequency_hz)
    if not (1.0 <= fm <= 1e5):                  # the configuration's range (NaN fails too)
        return f"mesh_frequency_hz = {fm!r} (allowed: [1, 1e5] Hz)"
    tau = nparray(msg.cycle_position)
    if tau.size < 2 or not np.all(np.isfinite(tau)) or np.any(np.diff(tau) <= 0) or tau[0] < 0 or tau[-1] >= 1:
        return "cycle_position is not >= 2 finite, increasing positions in [0, 1)"
    for name in SOLUTION_SIGNALS:
        a = nparray(getattr(msg, name))
        if a.shape != tau.shape:
            return f"{name} has length {a.size}, cycle_position {tau.size}"
        if not np.all(np.isfinite(a)):
            return f"{name} holds non-finite values"
        if np.any(np.abs(a) > SIGNAL_LIMIT):     # interpolation of such values overflows to inf
            return f"{name} holds values beyond +-{SIGNAL_LIMIT:g} (allowed: |value| <= {SIGNAL_LIMIT:g})"
    return ""


# ---------------------------------------------------------------------------------------------
# parameters

def declare(node, name: str, default, description: str, lo=None, hi=None, step=0, read_only=False):
    """Declare a parameter with a descriptor (and a range for numbers); return its value.
    default may be a Parameter.Type for a parameter that is unset unless given."""
    d = ParameterDescriptor(description=description, read_only=read_only)
    if lo is not None:
        is_int = isinstance(default, int) and not isinstance(default, bool) or default == Parameter.Type.INTEGER
        if is_int:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step))]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=float(step))]
    p = node.declare_parameter(name, default, d)
    node.__dict__.setdefault("_tribodyn_declared", set()).add(name)
    return p.value


def freeze_parameters(node):
    """Refuse later updates of the parameters declared with `declare`: the nodes read them once,
    at start-up, so an accepted update would report a change that never takes effect. (Type,
    range and read-only checks of the descriptors come first and give their own reason.)"""
    from rcl_interfaces.msg import SetParametersResult
    frozen = set(node.__dict__.get("_tribodyn_declared", ()))

    def refuse(params):
        names = [p.name for p in params if p.name in frozen]
        if names:
            return SetParametersResult(successful=False, reason=f"{', '.join(names)}: read at start-up only; "
                                       "restart the node with --ros-args -p NAME:=VALUE")
        return SetParametersResult(successful=True)
    node.add_on_set_parameters_callback(refuse)


def stream_qos(value: str) -> QoSProfile:
    """The QoS of the sensor stream topics for the parameter stream_reliability."""
    if value not in STREAM_RELIABILITY:
        from tribodyn.core.errors import InputError
        raise InputError("stream_reliability", value, "one of " + ", ".join(STREAM_RELIABILITY))
    return STREAM_RELIABILITY[value]


def param_or_none(node, name: str):
    """Value of a parameter declared without default, or None if it was not given."""
    from rclpy.exceptions import ParameterUninitializedException
    try:
        p = node.get_parameter(name)
    except ParameterUninitializedException:
        return None
    return None if p.type_ == Parameter.Type.NOT_SET else p.value


# ---------------------------------------------------------------------------------------------
# diagnostics

LEVEL = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR,
         "stale": DiagnosticStatus.STALE}


class Diagnostics:
    """Publishes one DiagnosticStatus per call on /diagnostics (name: the node's full name)."""

    def __init__(self, node):
        self.node = node
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", DIAG_QOS)
        self.counts = {k: 0 for k in LEVEL}

    def report(self, level: str, message: str, **values):
        self.counts[level] += 1
        st = DiagnosticStatus(level=LEVEL[level], name=self.node.get_fully_qualified_name(), message=message,
                              hardware_id="tribodyn",
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(arr)
        text = f"{message} {values if values else ''}".rstrip()
        logger = self.node.get_logger()
        # one call site per severity: rclpy refuses a severity change at the same call site
        if level == "ok":
            logger.info(text)
        elif level == "error":
            logger.error(text)
        else:
            logger.warning(text)


# ---------------------------------------------------------------------------------------------
# run isolation

RUN_TOKEN_DESCRIPTION = ("take only the messages of this run: run_id equal to it or to it + '-<k>' "
                         "(tribodyn up sets a fresh one; '' = every run)")


def run_matches(token: str, run_id: str) -> bool:
    """Whether run_id belongs to the run `token` ('' = to every run): the token itself, or
    token-<k> for the later runs of one dynamics node (repeat, ~/solve)."""
    return not token or run_id == token or run_id.startswith(token + "-")


class RunFilter:
    """Drops the messages of another run, and forged ones that name another run (whatever carries a
    run_id), counting them: the first from each run_id on each topic is reported on /diagnostics
    (WARN, with the counts so far), and close() reports the totals."""

    def __init__(self, diag: "Diagnostics", token: str):
        self.diag, self.token = diag, token
        self.dropped: dict[str, int] = {}        # topic -> messages dropped
        self.seen: set = set()

    def accepts(self, topic: str, run_id: str) -> bool:
        if run_matches(self.token, run_id):
            return True
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        if (topic, run_id) not in self.seen and len(self.seen) < 1000:
            self.seen.add((topic, run_id))
            self.diag.report("warn", f"dropped a message of another run on {topic}", run_id=run_id[:64],
                             run_token=self.token, dropped=self.dropped[topic])
        return False

    def close(self):
        if self.dropped:
            self.diag.report("warn", "dropped messages of other runs", run_token=self.token,
                             dropped=sum(self.dropped.values()),
                             **{f"dropped:{t}": n for t, n in sorted(self.dropped.items())})


# ---------------------------------------------------------------------------------------------
# main loop

class Stop:
    """Set by SIGINT/SIGTERM; nodes poll it between spins so every node closes cleanly."""
    requested = False
    signum = 0
    interruptible = True     # a second signal interrupts a long callback (False: the recorder, whose
    closing = False          # callbacks are short and must not be torn); while closing, signals wait
    orphaned = False         # the supervisor that started this node is gone


def _on_signal(signum, frame):
    # first signal: stop at the next spin (files closed cleanly); a second one (e.g. the
    # supervisor's SIGTERM after its SIGINT grace period) interrupts a long callback as well,
    # but never the close: a recording gets its summary however many signals come
    if Stop.requested and Stop.interruptible and not Stop.closing:
        raise KeyboardInterrupt
    Stop.requested = True
    Stop.signum = Stop.signum or signum


def init(args=None):
    """rclpy.init with our own SIGINT/SIGTERM handling (files are closed, not torn)."""
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)


ORPHAN_GRACE_S = 1.2     # a node whose supervisor died gets this long to close its files, then exits


def watch_supervisor(environ=os.environ) -> bool:
    """If started by the supervisor: SIGTERM (a clean stop) as soon as it dies, by the kernel
    (PR_SET_PDEATHSIG), and a watchdog thread that ends the process ORPHAN_GRACE_S later should
    the clean stop not finish (a long callback). True if watching."""
    want = environ.get(SUPERVISOR_PID_ENV, "")
    if not want.isdigit():
        return False
    parent = int(want)
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))      # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass                                                              # the watchdog still works
    import threading
    import time

    def watchdog():
        while os.getppid() == parent:
            time.sleep(0.1)
        Stop.orphaned = True
        if not Stop.requested:
            os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(ORPHAN_GRACE_S)
        os._exit(1)
    threading.Thread(target=watchdog, name="supervisor-watchdog", daemon=True).start()
    return True


def params_file_problem(args) -> str:
    """'' if every --params-file in args is a readable YAML mapping, else one line saying why
    (checked before rclpy, whose parser would answer with a traceback)."""
    import yaml
    for i, a in enumerate(args):
        if a != "--params-file" or i + 1 >= len(args):
            continue
        path = args[i + 1]
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f)
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            return f"--params-file {path}: not a readable YAML file ({' '.join(str(exc).split())[:200]})"
        if not isinstance(data, dict):
            return f"--params-file {path}: not a ROS 2 parameter file (a mapping of node names)"
    return ""


def node_main(factory, args=None, period: float = 0.05) -> int:
    """Run one node until it says it is done (node.done) or a signal arrives; then node.close().
    Returns node.exit_code (0 by default)."""
    args = sys.argv if args is None else args
    watch_supervisor()
    Stop.interruptible = bool(getattr(factory, "interruptible", True))
    name = getattr(factory, "__name__", "node")
    why = params_file_problem(args)
    if why:
        print(f"{name}: error: {why}", file=sys.stderr)
        return 2
    try:
        init(args)
    except Exception as exc:      # e.g. an unreadable --params-file (rclpy's RCLError): one line
        text = " ".join(str(exc).split())[:300]
        print(f"{name}: error: bad --ros-args: {text}", file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        try:
            node = factory()
        except Exception as exc:
            from rclpy.exceptions import ParameterException
            from tribodyn.core.errors import InputError
            if isinstance(exc, (InputError, ParameterException)):
                # a bad parameter or configuration: one line, no traceback
                print(f"{getattr(factory, '__name__', 'node')}: error: {exc}".splitlines()[0], file=sys.stderr)
                return 2
            raise
        freeze_parameters(node)
        # a node may say how long it can wait (node.spin_timeout()): a spin costs about 0.1-0.3 ms
        # of CPU here, so a fixed short period is most of an otherwise idle node's load
        timeout = getattr(node, "spin_timeout", None)
        while not Stop.requested and not getattr(node, "done", False) and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=period if timeout is None else timeout())
            step = getattr(node, "step", None)
            if step is not None:
                step()
        code = int(getattr(node, "exit_code", 0))
    except KeyboardInterrupt:
        code = 130
    finally:
        Stop.closing = True        # from here on a signal waits until the files are closed
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code
