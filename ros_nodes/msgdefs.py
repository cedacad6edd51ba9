"""Full concatenated ros2msg definitions (MCAP schemas) and rosbag2-style QoS metadata.
No rclpy here: the recorder, `tribodyn rerun` and the tests share it.

A schema is the type's own .msg text followed by every type it depends on, depth first, each as
    ================================================================================
    MSG: pkg/Type
    <its .msg text>
the format rosbag2 and the MCAP ros2 profile use. The .msg texts come from the installed
packages' share/<pkg>/msg/ directories (ours: msgs_schema/tribodyn_msgs, installed by build.sh).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32", "uint32",
              "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def share_dir(pkg: str) -> Path:
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(pkg))
    except Exception:
        return Path(sys.prefix) / "share" / pkg


def msg_text(type_name: str) -> str:
    pkg, name = _split(type_name)
    p = share_dir(pkg) / "msg" / f"{name}.msg"
    if not p.is_file():
        raise FileNotFoundError(f"no .msg for {type_name}: {p}")
    return p.read_text()


def _split(type_name: str) -> tuple[str, str]:
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {type_name!r}")


def dependencies(type_name: str, text: str) -> list[str]:
    """Non-primitive field types of a .msg text, as 'pkg/Type', in order of appearance."""
    pkg, _ = _split(type_name)
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if re.match(r"^\S+\s+\w+\s*=", line):      # a constant (TYPE NAME = VALUE): primitive
            continue
        ftype = line.split()[0]
        base = re.sub(r"\[.*\]$", "", ftype)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        dep = base if "/" in base else f"{pkg}/{base}"
        if dep not in out:
            out.append(dep)
    return out


def full_definition(type_name: str) -> str:
    """The concatenated definition of type_name ('pkg/msg/Type' or 'pkg/Type')."""
    top = msg_text(type_name)
    seen: list[str] = []

    def visit(t: str, text: str):
        for d in dependencies(t, text):
            if d not in seen:
                seen.append(d)
                visit(d, msg_text(d))

    visit(type_name, top)
    parts = [top.rstrip("\n")]
    for d in seen:
        parts.append(f"{SEPARATOR}\nMSG: {d}\n{msg_text(d).rstrip(chr(10))}")
    return "\n".join(parts) + "\n"


# ---------------------------------------------------------------------------------------------
# QoS as rosbag2 (Jazzy, metadata version 9) writes it in the channel metadata offered_qos_profiles

INFINITE = (9223372036, 854775807)   # RMW_DURATION_INFINITE


def _duration(ns: int) -> tuple[int, int]:
    if ns <= 0:
        return (0, 0)
    if ns >= 9223372036854775807 or ns >= INFINITE[0] * 10**9:
        return INFINITE
    return (ns // 10**9, ns % 10**9)


def qos_yaml(profiles: list[dict]) -> str:
    """YAML list of QoS profiles; each dict: history, depth, reliability, durability (strings as
    rmw names them: keep_last, reliable, transient_local, ...), deadline_ns, lifespan_ns,
    liveliness, liveliness_lease_duration_ns, avoid_ros_namespace_conventions."""
    lines = []
    for p in profiles:
        lines.append(f"- history: {p.get('history', 'keep_last')}")
        lines.append(f"  depth: {int(p.get('depth', 0))}")
        lines.append(f"  reliability: {p.get('reliability', 'reliable')}")
        lines.append(f"  durability: {p.get('durability', 'volatile')}")
        for key in ("deadline", "lifespan"):
            s, ns = _duration(int(p.get(f"{key}_ns", 0)))
            lines += [f"  {key}:", f"    sec: {s}", f"    nsec: {ns}"]
        lines.append(f"  liveliness: {p.get('liveliness', 'automatic')}")
        s, ns = _duration(int(p.get("liveliness_lease_duration_ns", 0)))
        lines += ["  liveliness_lease_duration:", f"    sec: {s}", f"    nsec: {ns}"]
        lines.append(f"  avoid_ros_namespace_conventions: {'true' if p.get('avoid_ros_namespace_conventions') else 'false'}")
    return "\n".join(lines) + ("\n" if lines else "")


def parse_qos_yaml(text: str) -> list[dict]:
    """The inverse of qos_yaml (enough for replay): list of dicts with the same keys."""
    import yaml
    out = []
    for p in yaml.safe_load(text) or []:
        d = dict(p)
        for key in ("deadline", "lifespan", "liveliness_lease_duration"):
            v = d.pop(key, {"sec": 0, "nsec": 0}) or {"sec": 0, "nsec": 0}
            d[f"{key}_ns"] = (int(v["sec"]), int(v["nsec"]))
        out.append(d)
    return out
