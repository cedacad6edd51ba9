"""`tribodyn up`: the node suite, end to end (DESIGN §4).

Starts the nodes (recorder, rerun bridge, EHL, sensor publisher, dynamics) as separate processes
under the supervisor, converges the coupled model over the ROS exchange, streams the converged
signals for --duration seconds of sim time, writes the MCAP recording and the rerun dashboard,
prints where they are and exits 0 (3 if the coupled solve did not converge, 1 if a node failed).
Ctrl-C stops every node cleanly. rclpy is imported only inside run().
"""
from __future__ import annotations

import json
import os
import socket
import sys
import tempfile
import time
import uuid
from pathlib import Path

from tribodyn.core.errors import InputError, check_int, check_range

from . import _foxglove
from ._common import add_operating_args, config_from_args, emit_json, writable_file

SUITE_NODES = ("dynamics", "ehl", "sensor_publisher", "recorder", "rerun_bridge")


def domain_lock() -> socket.socket:
    """Held while this `up` runs: one suite per ROS domain and network namespace (the DDS traffic is
    loopback only, so that is everything it can reach). An abstract unix socket: it belongs to the
    network namespace and is released by the kernel when the process dies, however it dies."""
    domain = os.environ.get("ROS_DOMAIN_ID", "0") or "0"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.bind(f"\0tribodyn-up-ros-domain-{domain}")
    except OSError:
        s.close()
        raise InputError("ROS_DOMAIN_ID", domain, "a domain no other tribodyn up uses",
                         "another tribodyn up is running on it: wait for it, or set ROS_DOMAIN_ID to another "
                         "value (0-101) for this run") from None
    return s


def suite_on_graph(node) -> str:
    """A node of a tribodyn suite on the graph ('' if none). Only a warning: the graph also lists, for
    up to a lease duration, the nodes of a suite that was just killed (its participants are not
    gone from discovery yet), so refusing on it would refuse the rerun after a crash. The lock
    decides; the run token keeps the results apart whatever else is on the domain."""
    names = [name for name, ns in node.get_node_names_and_namespaces() if ns == "/tribodyn" and name in SUITE_NODES]
    return f"/tribodyn/{names[0]}" if names else ""


# one SensorBlock is one DDS message: 5 channels x block_size float64. Larger blocks are lost whole
# by a best-effort reader as soon as one fragment is (the whole stream, at 40 MB a block)
MAX_BLOCK_BYTES = 1024 * 1024
RECORD_BYTES_PER_SAMPLE = 2 * 5 * 8       # SensorBlock + DynamicTransmissionError (DTE again), float64


def check_stream_fits(args, record: Path, free_bytes: int | None = None) -> None:
    """A recording that fits the disk it goes to (estimated from the rate and duration)."""
    estimate = RECORD_BYTES_PER_SAMPLE * float(args.sample_rate) * float(args.duration)
    if free_bytes is None:
        import shutil
        free_bytes = shutil.disk_usage(record.parent).free
    if estimate > 0.9 * free_bytes:
        most = 0.9 * free_bytes / (RECORD_BYTES_PER_SAMPLE * float(args.sample_rate))
        raise InputError("--duration", args.duration, f"at most {most:.4g} s at --sample-rate {float(args.sample_rate):g}",
                         f"the recording would take about {estimate / 1e9:.3g} GB; {record.parent} has "
                         f"{free_bytes / 1e9:.3g} GB free")


def check_roughness_files(cfg) -> None:
    """Roughness traces read now (bad ones: one line, exit 2), not by the EHL node minutes later."""
    if cfg.roughness.kind == "file":
        from tribodyn.core.roughness import check_trace_files
        check_trace_files(cfg.roughness)


def _params(args, cfg, record: Path, rrd: Path, n_wait_sensors: int, token: str) -> dict:
    import yaml
    from tribodyn.ros_nodes.supervisor import DEFAULT_PARAMS
    p = yaml.safe_load(DEFAULT_PARAMS.read_text())
    dyn = p["/tribodyn/dynamics"]["ros__parameters"]
    for key in ("mesh_frequency_hz", "torque_nm", "temperature_c", "rq_um"):
        dyn.pop(key, None)                   # unset: the CLI's own rules decide (config_from_args)
    dyn.update(config_file=str(Path(args.config).resolve()) if args.config else "",
               overrides=list(args.set) or [""], coupled=not args.uncoupled, wait_for_subscribers=2)
    for opt, key in (("mesh_frequency", "mesh_frequency_hz"), ("temperature", "temperature_c"),
                     ("torque", "torque_nm"), ("rq", "rq_um")):
        v = getattr(args, opt)
        if v is not None:
            dyn[key] = float(v)
    sp = p["/tribodyn/sensor_publisher"]["ros__parameters"]
    sp.update(sample_rate_hz=float(args.sample_rate), duration_s=float(args.duration),
              real_time_factor=float(args.real_time_factor), noise_std_force_n=float(args.noise_force),
              noise_std_dte_m=float(args.noise_dte), noise_seed=int(args.seed), wait_for_subscribers=n_wait_sensors,
              block_size=int(args.block_size))
    p["/tribodyn/recorder"]["ros__parameters"]["output"] = str(record)
    p["/tribodyn/ehl"]["ros__parameters"]["wait_for_reply_subscribers"] = 2     # the dynamics node and the recorder
    if args.reliable_stream:             # lossless: the publisher is paced by the recorder's acknowledgements
        sp["stream_reliability"] = "reliable"
        p["/tribodyn/recorder"]["ros__parameters"]["stream_reliability"] = "reliable"
    rb = p["/tribodyn/rerun_bridge"]["ros__parameters"]
    rb.update(output=str(rrd), spawn_viewer=bool(args.viewer))
    for name in ("dynamics", "ehl", "sensor_publisher", "recorder", "rerun_bridge"):
        p[f"/tribodyn/{name}"]["ros__parameters"]["run_token"] = token     # each takes only this run's messages
    return p


def _mcap_counts(path: Path) -> dict:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        summ = make_reader(f).get_summary()
    if summ is None or summ.statistics is None:
        raise RuntimeError(f"{path}: no MCAP summary (recorder did not close the file)")
    topics = {summ.channels[cid].topic: int(n) for cid, n in summ.statistics.channel_message_counts.items()}
    return {"messages": int(summ.statistics.message_count), "topics": topics}


def run(args):
    cfg = config_from_args(args)                         # bad input: one line, exit 2, nothing started
    check_range("--duration", args.duration, 0.0, 3600.0, lo_open=True, unit="s")
    check_range("--sample-rate", args.sample_rate, 1.0, 1e7, unit="Hz")
    check_range("--real-time-factor", args.real_time_factor, 0.0, 1000.0)
    check_range("--noise-force", args.noise_force, 0.0, 1e6, unit="N")
    check_range("--noise-dte", args.noise_dte, 0.0, 1e-2, unit="m")
    check_range("--timeout", args.timeout, 1.0, 86400.0, unit="s")
    check_int("--block-size", args.block_size, 1, MAX_BLOCK_BYTES // 40)    # one block: at most 1 MiB
    check_int("--subscribers", args.subscribers, 0, 100)
    check_int("--seed", args.seed, 0, 2**31 - 1)
    fox_port = _foxglove.parse_port(args.foxglove)
    if fox_port is not None:
        _foxglove.check_port_free(fox_port)
    from tribodyn.ros_nodes.recorder import default_path
    record = Path(args.record) if args.record else default_path("mcap")
    if record.suffix != ".mcap":
        raise InputError("--record", str(record), "a file name ending in .mcap")
    rrd = Path(args.rerun) if args.rerun else record.with_suffix(".rrd")
    if rrd.suffix != ".rrd":
        raise InputError("--rerun", str(rrd), "a file name ending in .rrd")
    record, rrd = writable_file("--record", record.resolve()), writable_file("--rerun", rrd.resolve())
    check_stream_fits(args, record)
    check_roughness_files(cfg)
    lock = domain_lock()                                 # a second `up` on this ROS domain: one line, exit 2

    from tribodyn.ros_env import apply_loopback_env
    apply_loopback_env()
    import yaml
    from tribodyn.ros_nodes import _common as rc       # imports rclpy (loopback env applied first)
    from tribodyn.ros_nodes.supervisor import SUITE, Supervisor, suite_specs
    from diagnostic_msgs.msg import DiagnosticArray
    from tribodyn_msgs.msg import SolutionSummary
    import rclpy

    say = (lambda m: print(m, file=sys.stderr, flush=True)) if args.json else (lambda m: print(m, flush=True))
    work = Path(tempfile.mkdtemp(prefix="tribodyn-up-"))
    params = work / "params.yaml"
    token = uuid.uuid4().hex[:12]                        # this run's messages carry it as run_id
    p = _params(args, cfg, record, rrd, 2 + args.subscribers, token)
    if fox_port is not None:             # subscribes only to what its clients subscribe to
        p["/tribodyn/foxglove_bridge"] = {"ros__parameters": {"port": fox_port, "run_token": token}}
    params.write_text(yaml.safe_dump(p, sort_keys=False))
    nodes = SUITE + (("foxglove_bridge",) if fox_port is not None else ())
    sup = Supervisor(suite_specs(params, nodes), log_dir=work / "logs", echo=say)
    op = cfg.operating
    say(f"tribodyn up: fm = {op.mesh_frequency_hz:g} Hz, T1 = {op.torque_nm:g} N m, {op.temperature_c:g} C, "
        f"Rq = {cfg.roughness.rq_m * 1e6:g} um; nodes: {', '.join(s.name for s in sup.specs)}")

    rc.init([])
    node = rclpy.create_node("up", namespace="tribodyn")
    state = {"solution": None, "complete": None, "failed": None, "foreign": 0}

    def foreign(run_id: str) -> bool:
        if rc.run_matches(token, run_id):
            return False
        state["foreign"] += 1
        if state["foreign"] == 1:
            say(f"  ignoring messages of another run (run_id {run_id[:40]!r}; this run is {token})")
        return True

    def on_solution(m):
        if not foreign(m.run_id):
            state["solution"] = m

    def on_diag(arr):
        for st in arr.status:
            values = {kv.key: kv.value for kv in st.values}
            if "run_id" in values and foreign(values["run_id"]):
                continue
            if not st.name.startswith("/tribodyn/"):
                continue
            if st.name.endswith("/sensor_publisher") and st.message == "stream complete":
                state["complete"] = {kv.key: kv.value for kv in st.values}
            elif st.name.endswith("/sensor_publisher") and st.message.startswith("stream started"):
                say(f"  {st.message}")           # the sensor topics are live from here on
            elif st.name.endswith("/dynamics") and st.message.startswith("run failed"):
                state["failed"] = st.message
            elif st.name.endswith("/dynamics") and st.message.startswith("iteration "):
                say(f"  {st.message}")           # Eq. 12 residual after each EHL feedback
            elif st.name.endswith("/ehl") and st.message.startswith("EHL iteration "):
                say(f"  {st.message}")           # steps done and time left of a long engagement
            elif st.name.endswith("/foxglove_bridge") and st.message.startswith("serving "):
                say(f"  foxglove: {st.message} (layout: docs/foxglove-layout.json)")

    node.create_subscription(SolutionSummary, "solution", on_solution, rc.LATCHED_READER_QOS)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, rc.DIAG_QOS)
    t0 = time.monotonic()
    code, error = 0, ""
    try:
        end = time.monotonic() + 0.5                     # discovery of what is already there
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        other = suite_on_graph(node)
        if other:
            say(f"  warning: {other} is on this ROS graph (another suite, or one just stopped): this run takes "
                f"only its own messages (run_id {token})")
        sup.start()

        def wait(pred, timeout_s, what):
            end = time.monotonic() + timeout_s
            while not pred():
                if rc.Stop.requested:
                    raise KeyboardInterrupt
                if time.monotonic() > end:
                    raise TimeoutError(f"no {what} within {timeout_s:g} s")
                for name in sup.poll():
                    if name in ("dynamics", "ehl", "sensor_publisher", "recorder"):
                        raise RuntimeError(f"node {name} ended (log: {sup.children[name].log_path})")
                if state["failed"]:
                    raise RuntimeError(state["failed"])
                rclpy.spin_once(node, timeout_sec=0.05)

        wait(lambda: state["solution"] is not None, args.timeout, "converged solution")
        end = time.monotonic() + 0.2          # the last iteration's diagnostics, printed first
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        sol = state["solution"]
        say(f"{'converged' if sol.converged else 'NOT converged'} over ROS in {sol.iterations} iterations "
            f"({sol.solve_wall_s:.2f} s): DTE rms {sol.dte_rms_m:.4g} m, Fby rms {sol.fby_rms_n:.4g} N, "
            f"Fbx rms {sol.fbx_rms_n:.4g} N, contact loss {sol.contact_loss:.3f}" + (f" [{sol.error}]" if sol.error else ""))
        if not sol.converged:
            code, error = 3, sol.error or "not converged"
        else:
            rtf = args.real_time_factor
            budget = (args.duration / rtf if rtf > 0 else args.duration) + 60.0
            wait(lambda: state["complete"] is not None, budget, "end of the sensor stream")
            c = state["complete"]
            say(f"streamed {c.get('samples')} samples x {c.get('channels')} channels in {c.get('blocks')} blocks "
                f"at {float(c.get('sample_rate_hz', 0)):g} S/s ({args.duration:g} s sim time, "
                f"wall {float(c.get('wall_s', 0)):.2f} s)")
            # best-effort blocks still in flight reach the recorder and the bridge
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
    except KeyboardInterrupt:
        code, error = 130, "interrupted"
    except (TimeoutError, RuntimeError) as exc:
        code, error = 1, str(exc)
    finally:
        import signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)      # the nodes are stopped in order, whatever comes
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        codes = sup.stop()
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        lock.close()
    out = {"converged": bool(state["solution"].converged) if state["solution"] is not None else False,
           "recording": str(record), "rerun": str(rrd), "logs": str(work / "logs"),
           "wall_s": round(time.monotonic() - t0, 3), "node_exit_codes": codes}
    if state["solution"] is not None:
        s = state["solution"]
        out.update(run_id=s.run_id, iterations=int(s.iterations), residual_history=list(s.residual_history),
                   dte_rms_m=s.dte_rms_m, fby_rms_n=s.fby_rms_n, fbx_rms_n=s.fbx_rms_n,
                   contact_loss=s.contact_loss, solve_wall_s=s.solve_wall_s)
    if state["complete"]:
        out["stream"] = state["complete"]
    out["foreign_messages_ignored"] = state["foreign"]
    try:
        out["mcap"] = _mcap_counts(record)
        say(f"recording: {record} ({out['mcap']['messages']} messages on {len(out['mcap']['topics'])} topics)")
    except Exception as exc:  # a missing/unfinished file is a failure of the run
        code = code or 1
        error = error or f"recording: {exc}"
    if rrd.is_file() and rrd.stat().st_size > 0:
        say(f"dashboard: {rrd} (open with: rerun {rrd})")
    else:
        code = code or 1
        error = error or f"rerun recording {rrd} not written"
    if any(c not in (0, None) for c in codes.values()) and code == 0:
        code, error = 1, f"a node exited with an error: {codes} (logs: {work / 'logs'})"
    if error:
        out["error"] = error
        print(f"tribodyn up: error: {error}", file=sys.stderr)
    if code == 0 and not args.keep_logs:
        import shutil
        shutil.rmtree(work, ignore_errors=True)          # node logs are kept when something failed
        out.pop("logs")
    elif code != 0:
        print(f"tribodyn up: node logs in {work / 'logs'}", file=sys.stderr)
    if args.json:
        emit_json(out)
    return code


def register(sub):
    p = sub.add_parser("up", help="run the ROS 2 node suite: converge over ROS, stream, record, dashboard")
    add_operating_args(p)
    p.add_argument("--uncoupled", action="store_true", help="dynamics alone (Fs = Fr = cm = 0), no EHL exchange")
    p.add_argument("--duration", type=float, default=2.0, metavar="S", help="sim time streamed [s] (default 2)")
    p.add_argument("--record", metavar="FILE.mcap", help="MCAP recording (default recordings/tribodyn-<UTC>.mcap)")
    p.add_argument("--rerun", metavar="FILE.rrd", help="rerun recording (default: the MCAP name with .rrd)")
    p.add_argument("--viewer", action="store_true", help="also open a live rerun viewer")
    p.add_argument("--reliable-stream", action="store_true",
                   help="sensor streams with reliable QoS (lossless recording; default: sensor-data best effort)")
    p.add_argument("--sample-rate", type=float, default=51200.0, metavar="HZ", help="sensor rate per channel")
    p.add_argument("--block-size", type=int, default=1024, metavar="N", help="samples per SensorBlock")
    p.add_argument("--real-time-factor", type=float, default=1.0, metavar="X", help="sim s per wall s (0: max)")
    p.add_argument("--noise-force", type=float, default=0.0, metavar="N", help="bearing force noise std [N]")
    p.add_argument("--noise-dte", type=float, default=0.0, metavar="M", help="DTE noise std [m]")
    p.add_argument("--seed", type=int, default=0, help="noise seed")
    p.add_argument("--subscribers", type=int, default=0, metavar="N",
                   help="external subscribers of the sensor stream to wait for before streaming (10 s at most; "
                        "a Foxglove client subscribed to /tribodyn/sensors counts as one)")
    _foxglove.add_argument(p, "the suite's topics")
    p.add_argument("--timeout", type=float, default=1800.0, metavar="S", help="longest coupled solve [s]")
    p.add_argument("--keep-logs", action="store_true", help="keep the node logs also after a successful run")
    p.add_argument("--json", action="store_true", help="print one JSON object (progress goes to stderr)")
    p.set_defaults(func=run)
