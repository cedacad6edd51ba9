"""Configuration: defaults are the paper's example, validation checks physics, errors name fields."""
import json
import math
import subprocess
import sys

import pytest

from tribodyn.core.config import (Config, GearPair, Lubricant, MeshExcitation, OperatingPoint, Roughness,
                                  Supports, config_from_dict, load_config)
from tribodyn.core.errors import InputError

CLI = [sys.executable, "-m", "tribodyn"]


def test_defaults_are_the_paper_example():
    c = Config()
    assert c.gear.teeth_pinion == c.gear.teeth_gear == 50
    assert c.gear.module_m == 3e-3 and c.gear.face_width_m == 20e-3
    assert c.operating.torque_nm == 340 and c.operating.temperature_c == 90
    assert c.excitation.k0_n_per_m == 32.867e7
    assert c.roughness.kind == "smooth"


def test_half_backlash_default_matches_tooth_thinning():
    g = GearPair()
    # normal backlash = (pitch - 2 t) cos(phi) shared by two flanks; DESIGN: 0.136 mm -> l = 68 um
    normal = (math.pi * g.module_m - 2 * g.tooth_thickness_m) * math.cos(math.radians(g.pressure_angle_deg))
    assert normal / 2 == pytest.approx(g.half_backlash_m, rel=0.01)


@pytest.mark.parametrize("t_c, nu_expected", [(30, 37), (60, 13), (90, 6.2)])
def test_lubricant_viscosity_matches_design_estimates(t_c, nu_expected):
    # DESIGN §1 quotes about 37, 13, 6.2 cSt; 3% allows for its rounding
    assert Lubricant().kinematic_viscosity_cst(t_c) == pytest.approx(nu_expected, rel=0.03)


def test_lubricant_alpha_in_documented_range_and_overridable():
    lub = Lubricant()
    a90, a30 = lub.at(90).alpha_per_pa, lub.at(30).alpha_per_pa
    assert 5e-9 <= a90 < a30 <= 19.5e-9          # DESIGN: 5-19 GPa^-1 over 30-90 C
    st = Lubricant(eta0_pa_s=0.01, alpha_per_pa=1e-8).at(90)
    assert (st.eta0_pa_s, st.alpha_per_pa) == (0.01, 1e-8)


@pytest.mark.parametrize("field, kwargs", [
    ("operating.torque_nm", dict(torque_nm=-5)),
    ("operating.mesh_frequency_hz", dict(mesh_frequency_hz=float("nan"))),
    ("operating.torque_nm", dict(torque_nm=float("inf"))),
])
def test_operating_point_rejects_bad_values(field, kwargs):
    with pytest.raises(InputError) as e:
        OperatingPoint(**kwargs)
    assert e.value.field == field and "allowed" in str(e.value)


def test_temperature_outside_lubricant_model_rejected():
    with pytest.raises(InputError) as e:
        Config(operating=OperatingPoint(temperature_c=900))
    assert e.value.field == "operating.temperature_c" and "[0, 150]" in str(e.value)


def test_negative_roughness_rejected():
    with pytest.raises(InputError) as e:
        Roughness.from_rq(-0.3e-6)
    assert e.value.field == "roughness.rq_m"


def test_contact_ratio_below_one_rejected():
    # tips cut down to 152 mm: path of contact shorter than a base pitch
    with pytest.raises(InputError) as e:
        GearPair(outside_diameter_pinion_m=0.1515, outside_diameter_gear_m=0.1515)
    assert "contact ratio" in str(e.value)


def test_tip_interference_rejected():
    # a 20-tooth pinion against a gear with a very long addendum: the gear tip contacts beyond B1
    with pytest.raises(InputError) as e:
        GearPair(teeth_pinion=12, teeth_gear=88, center_distance_m=0.150, outside_diameter_pinion_m=0.042,
                 outside_diameter_gear_m=0.290, root_diameter_pinion_m=0.029)
    assert "interference" in str(e.value)


def test_nonpositive_stiffness_and_mass_rejected():
    for kw in (dict(m1_kg=0.0), dict(ky2_n_per_m=-1.0), dict(j1_kg_m2=float("nan"))):
        with pytest.raises(InputError) as e:
            Supports(**kw)
        assert e.value.field == "supports." + next(iter(kw))


def test_mesh_stiffness_must_stay_positive():
    with pytest.raises(InputError) as e:
        MeshExcitation(kq_n_per_m=(2e8, 1e8, 1e8))
    assert e.value.field == "excitation.kq_n_per_m"


def test_unknown_keys_and_sections_named():
    with pytest.raises(InputError) as e:
        config_from_dict({"operating": {"torqe_nm": 1}})
    assert e.value.field == "operating.torqe_nm"
    with pytest.raises(InputError) as e:
        config_from_dict({"gearz": {}})
    assert e.value.field == "gearz"


def test_toml_round_trip(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[operating]\ntorque_nm = 200.0\ntemperature_c = 60\n[roughness]\nkind = "synthetic"\nrq_m = 3e-7\n')
    c = load_config(p)
    assert c.operating.torque_nm == 200 and c.roughness.rq_m == 3e-7
    assert config_from_dict(c.to_dict()) == c


def test_toml_syntax_error_names_file_and_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[operating]\ntorque_nm = \n")
    with pytest.raises(InputError) as e:
        load_config(p)
    assert str(p) in str(e.value) and "line 2" in str(e.value)


def _cli(*args):
    return subprocess.run(CLI + list(args), capture_output=True, text=True, timeout=60)


def test_cli_config_show_json_echoes_overrides():
    r = _cli("config", "show", "--json", "--torque", "250", "--rq", "0.3")
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["operating"]["torque_nm"] == 250 and d["roughness"]["rq_m"] == pytest.approx(0.3e-6)
    assert d["derived"]["lubricant"]["eta0_pa_s"] > 0


@pytest.mark.parametrize("args, option", [
    (["--torque", "-5"], "--torque"), (["--mesh-frequency", "nan"], "--mesh-frequency"),
    (["--rq", "-1"], "--rq"), (["--temperature", "900"], "--temperature"),
    (["--set", "supports.m1_kg=0"], "supports.m1_kg"),
])
def test_cli_bad_values_one_line_naming_option(args, option):
    r = _cli("config", "show", *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and "allowed" in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_cli_bad_toml_file_one_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[operating\n")
    r = _cli("config", "show", "--config", str(p))
    assert r.returncode == 2 and str(p) in r.stderr and "line 1" in r.stderr and "Traceback" not in r.stderr


def test_coupling_acceleration_choices_named():
    for bad, field, allowed in (({"acceleration": "broyden"}, "coupling.acceleration", "'auto', 'none', 'anderson'"),
                                ({"anderson_depth": 0}, "coupling.anderson_depth", "[1, 10]")):
        with pytest.raises(InputError) as e:
            config_from_dict({"coupling": bad})
        assert e.value.field == field and allowed in str(e.value)
