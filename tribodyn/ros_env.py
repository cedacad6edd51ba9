"""The loopback-only DDS environment every tribodyn rclpy process runs with (DEVELOPERS.md).

`apply_loopback_env()` must run before `import rclpy` (every module in ros_nodes/ calls it at the
top), and the supervisor passes the same environment, and the same `sys.executable`, to every
node it spawns (the PyPI ROS wheels' bootstrap guard, ../shared/ROS.md).

It sets
- ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (and drops ``ROS_STATIC_PEERS`` and the deprecated
  ``ROS_LOCALHOST_ONLY``),
- ``FASTRTPS_DEFAULT_PROFILES_FILE`` (the name Fast DDS 2.14, the Jazzy wheels' version, reads)
  and ``FASTDDS_DEFAULT_PROFILES_FILE`` (the name of Fast DDS >= 3) to ros_nodes/fastdds_loopback.xml:
  UDPv4 limited to 127.0.0.1 plus shared memory, built-in transports off, initial peer 127.0.0.1,
- ``RMW_IMPLEMENTATION=rmw_fastrtps_cpp`` (the profile is Fast DDS's),
- ``ROS_LOG_DIR`` to a temporary directory when none of HOME, ROS_HOME, ROS_LOG_DIR is set
  (rclpy.init needs one of them).

Override on purpose: ``TRIBODYN_DDS_OVERRIDE=1`` leaves the DDS variables exactly as the user set
them (for a real multi-machine ROS graph); tribodyn then prints a one-line warning once.
"""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

# a node started with this set to its parent's pid ends when that parent dies (ros_nodes._common.watch_supervisor):
# the supervisor sets it for its nodes, the tests for the nodes they start
SUPERVISOR_PID_ENV = "TRIBODYN_SUPERVISOR_PID"

PROFILE_PATH = Path(__file__).resolve().parent.parent / "ros_nodes" / "fastdds_loopback.xml"
OVERRIDE_VAR = "TRIBODYN_DDS_OVERRIDE"
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
_warned = False


def profile_path() -> Path:
    """The loopback profile: next to the installed tribodyn.ros_nodes package."""
    try:
        import tribodyn.ros_nodes as rn
        p = Path(rn.__file__).resolve().parent / "fastdds_loopback.xml"
        if p.is_file():
            return p
    except ImportError:  # pragma: no cover
        pass
    return PROFILE_PATH


def override_requested(env=None) -> bool:
    env = os.environ if env is None else env
    return env.get(OVERRIDE_VAR, "") == "1"


def apply_loopback_env(env=os.environ):
    """Set the loopback-only DDS variables in `env` (os.environ by default) and return it."""
    global _warned
    if override_requested(env):
        if not _warned and env is os.environ:
            print(f"tribodyn: {OVERRIDE_VAR}=1: DDS settings left as set by the user (traffic may leave loopback)",
                  file=sys.stderr)
            _warned = True
        return env
    xml = profile_path()
    if not xml.is_file():
        raise RuntimeError(f"tribodyn: the loopback DDS profile is missing: {xml}")
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    for var in PROFILE_VARS:
        env[var] = str(xml)
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env.pop("ROS_STATIC_PEERS", None)
    env.pop("ROS_LOCALHOST_ONLY", None)
    if not any(env.get(v) for v in ("ROS_LOG_DIR", "ROS_HOME", "HOME")):
        env["ROS_LOG_DIR"] = os.path.join(tempfile.gettempdir(), "tribodyn_ros_log")
    return env


def loopback_env(base=None) -> dict:
    """A copy of `base` (os.environ by default) with the loopback settings applied, for children."""
    env = dict(os.environ if base is None else base)
    return apply_loopback_env(env)


def is_loopback_env(env=None) -> bool:
    """True when `env` carries the loopback settings (what tests and the supervisor check)."""
    env = os.environ if env is None else env
    return (env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
            and all(env.get(v) and Path(env[v]).is_file() for v in PROFILE_VARS)
            and env.get("RMW_IMPLEMENTATION") == "rmw_fastrtps_cpp"
            and "ROS_STATIC_PEERS" not in env)
