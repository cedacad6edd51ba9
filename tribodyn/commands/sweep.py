"""`tribodyn sweep --from HZ --to HZ --step HZ [--direction up|down] [--uncoupled] --out FILE.csv`.

Points are solved in sweep order, each started from its neighbour's periodic state (continuation),
with a progress bar on stderr. One CSV row a point: mesh_frequency_hz and the point summary."""
from __future__ import annotations

import math
import sys

from tribodyn.core.errors import InputError

from ._common import add_operating_args, config_from_args, emit_json


def run(args):
    from tribodyn.core.sweep import progress_bar, run_sweep, sweep_frequencies, uncoupled_point
    for opt in ("from_hz", "to_hz", "step_hz"):
        v = getattr(args, opt)
        if not math.isfinite(v):
            raise InputError("--" + opt[:-3].replace("_", "-"), v, "a finite number")
    cfg = config_from_args(args)
    freqs = sweep_frequencies(args.from_hz, args.to_hz, args.step_hz, args.direction)
    if args.uncoupled:
        solver = uncoupled_point
    else:
        try:
            from tribodyn.core.coupling import solve_coupled_point as solver
        except ImportError:
            print("tribodyn sweep: error: the coupled sweep is not available yet (it lands with the coupling "
                  "issue); use --uncoupled", file=sys.stderr)
            return 2
    bar = None if args.quiet else progress_bar(sys.stderr)
    res = run_sweep(cfg, freqs, solver, direction=args.direction, progress=bar)
    path = res.to_csv(args.out)
    n_bad = sum(1 for r in res.rows if not r.get("converged", False))
    if args.json:
        emit_json({"out": str(path), "points": len(res.rows), "direction": args.direction,
                   "not_converged": n_bad, "harmonics": cfg.dynamics.harmonics})
    else:
        print(f"wrote {path} ({len(res.rows)} points, {args.direction}; {n_bad} not converged)")
    return 0


def register(sub):
    p = sub.add_parser("sweep", help="mesh-frequency sweep up or down with continuation")
    p.add_argument("--from", dest="from_hz", type=float, required=True, metavar="HZ")
    p.add_argument("--to", dest="to_hz", type=float, required=True, metavar="HZ")
    p.add_argument("--step", dest="step_hz", type=float, required=True, metavar="HZ")
    p.add_argument("--direction", choices=["up", "down"], default="up")
    p.add_argument("--uncoupled", action="store_true", help="dynamics alone (Fs = Fr = cm = 0)")
    p.add_argument("--out", required=True, metavar="FILE.csv")
    p.add_argument("--json", action="store_true", help="print a one-object JSON summary")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_operating_args(p, frequency=False)
    p.set_defaults(func=run)
