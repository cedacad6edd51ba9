"""A small process supervisor for the node suite (no `ros2 launch` on these machines).

    python -m tribodyn.ros_nodes.supervisor [--params-file FILE] [--nodes ehl,dynamics,...]

Starts each node as its own process with the same interpreter (sys.executable: the PyPI ROS
wheels' bootstrap guard, ../shared/ROS.md) and the loopback-only DDS environment
(tribodyn.ros_env), restarts a node that crashes (up to max_restarts), and stops all of them on
Ctrl-C / SIGTERM: SIGINT first (nodes close their files), SIGTERM after a grace period, SIGKILL
last. Children run in their own session, so a terminal's Ctrl-C reaches only the supervisor,
which stops producers before the recorder and the rerun bridge. A node ends by itself when the
supervisor dies, however (ros_nodes/_common.watch_supervisor). No rclpy in this module.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from tribodyn.ros_env import SUPERVISOR_PID_ENV, loopback_env

# start order; stop order is the reverse (recorder and bridge stop last)
SUITE = ("recorder", "rerun_bridge", "ehl", "sensor_publisher", "dynamics")
OPTIONAL = ("foxglove_bridge",)        # started only when named (tribodyn up --foxglove); stopped first
MODULES = {
    "recorder": "tribodyn.ros_nodes.recorder",
    "rerun_bridge": "tribodyn.ros_nodes.rerun_bridge",
    "ehl": "tribodyn.ros_nodes.ehl_node",
    "sensor_publisher": "tribodyn.ros_nodes.sensor_publisher",
    "dynamics": "tribodyn.ros_nodes.dynamics_node",
    "foxglove_bridge": "tribodyn.ros_nodes.foxglove_bridge",
}
DEFAULT_PARAMS = Path(__file__).resolve().parent / "paper_example.yaml"
# exit codes that end a node for good: done (0), bad parameter (2), coupled loop not converged (3)
NO_RESTART = (0, 2, 3)


@dataclass
class NodeSpec:
    name: str
    module: str
    ros_args: list = field(default_factory=list)   # after --ros-args
    restart: bool = True
    max_restarts: int = 3
    grace_s: float = 3.0          # after SIGINT, before SIGTERM (a busy node exits on the second signal)


@dataclass
class Child:
    spec: NodeSpec
    proc: subprocess.Popen
    log_path: Path | None
    restarts: int = 0
    exited: int | None = None          # exit code once it ended for good


class Supervisor:
    def __init__(self, specs: list[NodeSpec], env: dict | None = None, log_dir: str | Path | None = None,
                 python: str = sys.executable, echo=None):
        self.specs = list(specs)
        self.env = loopback_env(env)
        self.log_dir = Path(log_dir) if log_dir else None
        self.python = python
        self.children: dict[str, Child] = {}
        self.stopping = False
        self.echo = echo or (lambda msg: print(msg, file=sys.stderr, flush=True))
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)

    def command(self, spec: NodeSpec) -> list[str]:
        return [self.python, "-m", spec.module, "--ros-args", *spec.ros_args]

    def _spawn(self, spec: NodeSpec, restarts: int = 0) -> Child:
        log_path = None
        if self.log_dir:
            log_path = self.log_dir / f"{spec.name}.log"
            out = open(log_path, "ab")
        else:
            out = None
        env = {**self.env, SUPERVISOR_PID_ENV: str(os.getpid())}    # the node ends when we die
        proc = subprocess.Popen(self.command(spec), env=env, stdout=out, stderr=subprocess.STDOUT if out else None,
                                start_new_session=True)
        if out:
            out.close()
        child = Child(spec, proc, log_path, restarts)
        self.children[spec.name] = child
        return child

    def start(self):
        for spec in self.specs:
            self._spawn(spec)
        return self

    def poll(self) -> list[str]:
        """Restart crashed nodes; return the names that ended for good since the last call."""
        ended = []
        for name, ch in list(self.children.items()):
            if ch.exited is not None:
                continue
            rc = ch.proc.poll()
            if rc is None:
                continue
            # 2 (bad parameter) and 3 (not converged) are answers, not crashes: a restart repeats them
            if self.stopping or rc in NO_RESTART or not ch.spec.restart or ch.restarts >= ch.spec.max_restarts:
                ch.exited = rc
                ended.append(name)
                if rc != 0 and not self.stopping:
                    self.echo(f"supervisor: {name} exited with {rc}" + (f" (log: {ch.log_path})" if ch.log_path else ""))
                continue
            self.echo(f"supervisor: {name} crashed (exit {rc}); restart {ch.restarts + 1}/{ch.spec.max_restarts}")
            self._spawn(ch.spec, ch.restarts + 1)
        return ended

    def alive(self, name: str) -> bool:
        ch = self.children.get(name)
        return ch is not None and ch.exited is None and ch.proc.poll() is None

    def pid(self, name: str) -> int:
        return self.children[name].proc.pid

    def stop(self, names=None, grace_s: float | None = None) -> dict:
        """Stop the named nodes (all by default) in reverse start order; return their exit codes.
        grace_s (default: each node's own) is the wait between SIGINT and SIGTERM."""
        self.stopping = True
        order = [s for s in reversed(self.specs) if names is None or s.name in names]
        return {s.name: self._stop_one(s.name, s.grace_s if grace_s is None else grace_s)
                for s in order if s.name in self.children}

    def _stop_one(self, name: str, grace_s: float):
        ch = self.children[name]
        p = ch.proc
        for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if p.poll() is not None:
                break
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                if sig != signal.SIGKILL:
                    self.echo(f"supervisor: {name} ignored {signal.Signals(sig).name}")
        ch.exited = p.poll()
        return ch.exited

    def run(self, poll_s: float = 0.2) -> int:
        """Foreground mode: run until a signal or until every node ended; 0 if all ended with 0."""
        stop = {"flag": False}

        def on_signal(signum, frame):
            stop["flag"] = True
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            self.start()
            while not stop["flag"]:
                self.poll()
                if all(ch.exited is not None for ch in self.children.values()):
                    break
                time.sleep(poll_s)
        finally:
            codes = self.stop()
            for s, h in old.items():
                signal.signal(s, h)
        return 0 if all(c in (0, None) for c in codes.values()) else 1


def suite_specs(params_file: str | Path | None = None, nodes=SUITE, extra: dict | None = None,
                restart: bool = True) -> list[NodeSpec]:
    """Specs of the standard suite; extra maps a node name to more --ros-args."""
    specs = []
    for name in SUITE + OPTIONAL:
        if name not in nodes:
            continue
        args = ["--params-file", str(params_file)] if params_file else []
        args += list((extra or {}).get(name, []))
        # the file writers get time to finish their files
        specs.append(NodeSpec(name, MODULES[name], args, restart=restart,
                              grace_s=15.0 if name in ("recorder", "rerun_bridge") else 3.0))
    return specs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tribodyn.ros_nodes.supervisor", description=__doc__.splitlines()[0])
    ap.add_argument("--params-file", default=str(DEFAULT_PARAMS), help="ROS 2 parameter YAML for every node")
    ap.add_argument("--nodes", default=",".join(SUITE), help="comma-separated subset of " + ",".join(SUITE + OPTIONAL))
    ap.add_argument("--log-dir", default=None, help="write each node's output to LOG_DIR/<node>.log")
    a = ap.parse_args(argv)
    nodes = [n for n in a.nodes.split(",") if n]
    bad = [n for n in nodes if n not in MODULES]
    if bad:
        ap.exit(2, f"supervisor: error: --nodes: unknown node {bad[0]!r}: allowed {', '.join(SUITE + OPTIONAL)}\n")
    return Supervisor(suite_specs(a.params_file, nodes), log_dir=a.log_dir).run()


if __name__ == "__main__":
    raise SystemExit(main())
