"""Options shared by the commands, and their mapping onto the validated Config."""
from __future__ import annotations

import json
import math
import sys

from tribodyn.core.config import Config, Roughness, load_config
from tribodyn.core.errors import InputError, check_range


def add_operating_args(p, frequency: bool = True):
    p.add_argument("--config", metavar="FILE.toml", help="TOML configuration (sections as `tribodyn config show`)")
    if frequency:
        p.add_argument("--mesh-frequency", type=float, metavar="HZ", help="mesh frequency fm [Hz] (default 3000)")
    p.add_argument("--rq", type=float, metavar="UM", help="rms roughness Rq of both surfaces [um]; 0 = smooth")
    p.add_argument("--temperature", type=float, metavar="C", help="lubricant inlet temperature [C] (default 90)")
    p.add_argument("--torque", type=float, metavar="NM", help="pinion torque T1 [N m] (default 340)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override any configuration key (value parsed as JSON, else string)")


def _parse_set(item: str):
    if "=" not in item or "." not in item.split("=", 1)[0]:
        raise InputError("--set", item, "SECTION.KEY=VALUE")
    key, raw = item.split("=", 1)
    try:
        val = json.loads(raw)
    except json.JSONDecodeError:
        val = raw
    return key, val


def config_from_args(args) -> Config:
    overrides = dict(_parse_set(s) for s in getattr(args, "set", []) or [])
    opt = {}
    for option, dotted in (("mesh_frequency", "operating.mesh_frequency_hz"), ("temperature", "operating.temperature_c"),
                           ("torque", "operating.torque_nm")):
        v = getattr(args, option, None)
        if v is not None:
            opt[dotted] = (option, v)
    for dotted, (option, v) in opt.items():
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError("--" + option.replace("_", "-"), v, "a finite number")
        overrides[dotted] = v
    try:
        cfg = load_config(getattr(args, "config", None), overrides)
    except InputError as exc:
        # name the CLI option the user typed, not only the config key
        for dotted, (option, _) in opt.items():
            if exc.field == dotted:
                raise InputError("--" + option.replace("_", "-"), exc.value, exc.allowed) from None
        raise
    rq = getattr(args, "rq", None)
    if rq is not None:
        rq_um = check_range("--rq", rq, 0.0, 5.0, unit="um")
        cfg = cfg.replace(roughness=Roughness.from_rq(rq_um * 1e-6, cfg.roughness.seed))
    return cfg


def emit_json(obj) -> None:
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
