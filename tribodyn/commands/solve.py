"""`tribodyn solve [--mesh-frequency HZ] [--uncoupled] [--json]`: one operating point.

--uncoupled: the periodic steady state of the dynamics alone (Fs = Fr = cm = 0). Without it the
coupled tribo-dynamic solver (tribodyn.core.coupling.solve_coupled) is used when available."""
from __future__ import annotations

import sys

from ._common import add_operating_args, config_from_args, emit_json


def run(args):
    cfg = config_from_args(args)
    if args.uncoupled:
        from tribodyn.core.dynamics import solve_periodic
        summary = solve_periodic(cfg).summary()
    else:
        try:
            from tribodyn.core.coupling import solve_coupled
        except ImportError:
            print("tribodyn solve: error: the coupled solver is not available yet (it lands with the coupling "
                  "issue); use --uncoupled", file=sys.stderr)
            return 2
        summary = solve_coupled(cfg).summary()
    if args.json:
        emit_json(summary)
    else:
        for k, v in summary.items():
            print(f"{k} = {v}")
    return 0 if summary.get("converged", False) else 3


def register(sub):
    p = sub.add_parser("solve", help="periodic steady state at one mesh frequency")
    p.add_argument("--uncoupled", action="store_true", help="dynamics alone (Fs = Fr = cm = 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_operating_args(p)
    p.set_defaults(func=run)
