"""`tribodyn config show [--json]`: the effective configuration after file and overrides."""
from __future__ import annotations

from ._common import add_operating_args, config_from_args


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def to_toml(d: dict) -> str:
    out = []
    for sec, vals in d.items():
        out.append(f"[{sec}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in vals.items() if v is not None]
        out.append("")
    return "\n".join(out)


def run(args):
    cfg = config_from_args(args)
    d = cfg.to_dict()
    st = cfg.lubricant_state()
    if args.json:
        d["derived"] = {"lubricant": st.__dict__}
        import json
        print(json.dumps(d, indent=2))
    else:
        print(to_toml(d), end="")
        print(f"# lubricant at {st.temperature_c:g} C: nu = {st.kinematic_viscosity_cst:.3g} cSt, "
              f"eta0 = {st.eta0_pa_s:.4g} Pa s, alpha = {st.alpha_per_pa:.4g} 1/Pa")
    return 0


def register(sub):
    p = sub.add_parser("config", help="show the effective configuration")
    p.add_argument("action", choices=["show"])
    p.add_argument("--json", action="store_true", help="print JSON instead of TOML")
    add_operating_args(p)
    p.set_defaults(func=run)
