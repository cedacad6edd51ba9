"""`tribodyn modes [--json]`: undamped natural frequencies of the mean-stiffness model (rigid mode left out)."""
from __future__ import annotations

from ._common import add_operating_args, config_from_args, emit_json


def run(args):
    from tribodyn.core.dynamics import modes
    cfg = config_from_args(args)
    f = [float(v) for v in modes(cfg)]
    if args.json:
        emit_json({"frequencies_hz": f})
    else:
        print("undamped natural frequencies of the mean-stiffness model [Hz]: " + ", ".join(f"{v:.1f}" for v in f))
    return 0


def register(sub):
    p = sub.add_parser("modes", help="natural frequencies of the mean-stiffness 6-DOF model")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_operating_args(p, frequency=False)
    p.set_defaults(func=run)
