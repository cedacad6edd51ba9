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

from tribodyn.ros_env import loopback_env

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
    return subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def have_tcpdump() -> bool:
    return shutil.which("tcpdump") is not None
