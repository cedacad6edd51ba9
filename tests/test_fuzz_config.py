"""Property-based: arbitrary configuration files and CLI options never raise an unhandled
exception; every refusal is an InputError (exit 2) that names the offending field or option."""
import contextlib
import io
import tomllib

from hypothesis import HealthCheck, given, settings, strategies as st

from tribodyn.cli import main
from tribodyn.core.config import SECTIONS, config_from_dict, load_config
from tribodyn.core.errors import InputError
from dataclasses import fields

KEYS = {sec: [f.name for f in fields(cls)] for sec, cls in SECTIONS.items()}
values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.booleans(),
    st.text(max_size=12), st.lists(st.floats(-1e9, 1e9), max_size=4),
)


@st.composite
def config_dicts(draw):
    d = {}
    for _ in range(draw(st.integers(0, 4))):
        sec = draw(st.sampled_from(list(KEYS) + ["bogus"]))
        keys = KEYS.get(sec, ["x"]) + ["bogus_key"]
        d.setdefault(sec, {})[draw(st.sampled_from(keys))] = draw(values)
    return d


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(config_dicts())
def test_config_dicts_validate_or_name_field(d):
    try:
        config_from_dict(d)
    except InputError as exc:
        named = exc.field.split(".")[0].split("[")[0]
        assert named in d or named in KEYS or exc.field.startswith("--"), exc.field
        assert "allowed" in str(exc)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                   HealthCheck.function_scoped_fixture])
@given(st.text(max_size=80))
def test_arbitrary_toml_text_is_refused_cleanly(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("cfg") / "f.toml"
    try:
        p.write_text(text, encoding="utf-8")
    except UnicodeEncodeError:
        return
    try:
        load_config(p)
    except InputError as exc:
        assert (exc.field == "--config" or exc.field.split(".")[0] in KEYS
                or exc.allowed.startswith("one of the sections")), exc


OPTIONS = ["--torque", "--mesh-frequency", "--rq", "--temperature"]
option_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                          st.text(alphabet="0123456789.-e+naif", max_size=8))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(OPTIONS), option_values), min_size=1, max_size=3))
def test_cli_options_refused_with_option_named(pairs):
    argv = ["config", "show", "--json"]
    for opt, val in pairs:
        argv += [opt + "=" + val]
    err, out = io.StringIO(), io.StringIO()
    code = None
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as e:   # argparse type errors
            code = e.code
    if code != 0:
        assert code == 2
        msg = err.getvalue().strip()
        assert len(msg.splitlines()) == 1 and "Traceback" not in msg
        assert any(o in msg for o in OPTIONS) or "argument" in msg, msg
