"""`tribodyn report [--plan full|quick|smooth|rough] [--out DIR]`: paper Figs 5-12 and the DESIGN §2 table."""
from __future__ import annotations

import os
from pathlib import Path

from tribodyn.core.errors import check_int


def run(args):
    from tribodyn.report import run_report
    workers = check_int("--workers", args.workers, 1, 256)
    md = run_report(Path(args.out), args.plan, workers, reuse=not args.recompute)
    print(f"wrote {md} and its figures in {md.parent}")
    return 0


def register(sub):
    p = sub.add_parser("report", help="reproduce the paper's figures and check its claims")
    p.add_argument("--plan", choices=["full", "quick", "smooth", "rough"], default="full",
                   help="full: paper resolution, all surfaces; quick: coarse; smooth: smooth surfaces only")
    p.add_argument("--out", default="docs/report", metavar="DIR")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    p.add_argument("--recompute", action="store_true", help="ignore DIR/data.json and solve again")
    p.set_defaults(func=run)
