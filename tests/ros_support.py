"""Helpers for the ROS tests: loopback env, the netns guard, bounded subprocesses.

Every test that starts rclpy calls `require_netns()` first: outside ../shared/tools/netns-run it
fails (never skips), so no test can ever put DDS traffic on a real interface.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tribodyn.ros_env import SUPERVISOR_PID_ENV, loopback_env

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
LEAK_CHECK = ROOT.parent / "shared" / "tools" / "dds-leak-check"


def require_netns():
    if os.environ.get("TRIBODYN_NETNS") != "1":
        pytest.fail("ROS tests must run inside ../shared/tools/netns-run (private network namespace)")


def ros_env(tmp_path: Path | None = None, **extra) -> dict:
    env = loopback_env()
    env.setdefault("ROS_LOG_DIR", str((tmp_path or ROOT / "build") / "ros_log"))
    env["PYTHONUNBUFFERED"] = "1"
    env.update({k: str(v) for k, v in extra.items()})
    return env


def run(cmd, env, timeout=60, cwd=ROOT, check=True):
    """Run a command with a hard timeout; on failure show its output."""
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if check and p.returncode != 0:
        raise AssertionError(f"{cmd} exited {p.returncode}\nstdout:\n{p.stdout[-3000:]}\nstderr:\n{p.stderr[-3000:]}")
    return p


def start(cmd, env, cwd=ROOT):
    """A background process of the test; a node among them ends when the test process dies (a
    killed pytest run left its nodes running), as under the supervisor."""
    env = {**env, SUPERVISOR_PID_ENV: str(os.getpid())}
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def have_tcpdump() -> bool:
    return shutil.which("tcpdump") is not None


def core_fingerprint() -> str:
    """sha256 of tribodyn.core's sources. The ROS-vs-in-process checks compare it before and
    after: in a working tree that others edit live, a change of core/ during a test makes the
    comparison meaningless, and the test says so instead of failing on a different number."""
    import hashlib
    h = hashlib.sha256()
    for p in sorted((ROOT / "core").rglob("*.py")):       # core/ehl/ too
        h.update(str(p.relative_to(ROOT)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def require_same_core(before: str):
    if core_fingerprint() != before:
        pytest.skip("core/ sources changed while this test ran (live edits in the working tree): "
                    "ROS and in-process results come from different code")


_REFERENCE_CODE = """
import json, sys
from tribodyn.core.config import load_config
from tribodyn.core.coupling import solve_coupled
r = solve_coupled(load_config(None, json.loads(sys.argv[1])))
d = r.dynamics
out = {"summary": r.summary(),
       "arrays": {k: list(map(float, getattr(d, k))) for k in
                  ("cycle_position", "dte_m", "fbx1_n", "fby1_n", "fbx2_n", "fby2_n", "mesh_force_n")},
       "pair_sliding_friction_n": [list(map(float, row)) for row in r.pairs.sliding_friction_n]}
print(json.dumps(out))
"""


def reference_solution(overrides: dict, fingerprint: str) -> dict:
    """The in-process solve_coupled of the current sources, in a fresh interpreter (no ROS), so it
    runs the same code the nodes loaded; skips (saying why) if core/ changed meanwhile."""
    import json
    p = subprocess.run([PY, "-c", _REFERENCE_CODE, json.dumps(overrides)], capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    require_same_core(fingerprint)
    if p.returncode != 0:
        raise AssertionError(f"in-process reference failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])
