"""Typed, validated configuration of a tribo-dynamic run; the paper's example is the default.

Every section is a frozen dataclass validated in __post_init__; a bad value raises
`InputError` naming the dotted field (e.g. ``operating.torque_nm``) and its allowed range.
A TOML file holds the same sections and keys (see docs/config.md); `load_config` reads it and
`Config.replace_path` applies CLI overrides.

Sources: Table 1 (geometry), Table 2 (mesh excitation at 340 N m), §3 (supports), DESIGN §1
(mass, inertia, lubricant, half-backlash: derived or assumed, all overridable).
"""
from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path

from .errors import InputError, check_choice, check_int, check_range
from . import lubricant as lub


@dataclass(frozen=True)
class GearPair:
    """Spur gear pair geometry (Table 1) and material. Index 1 = pinion (driving), 2 = gear."""
    teeth_pinion: int = 50
    teeth_gear: int = 50
    module_m: float = 3.0e-3
    pressure_angle_deg: float = 20.0
    outside_diameter_pinion_m: float = 156.0e-3
    outside_diameter_gear_m: float = 156.0e-3
    root_diameter_pinion_m: float = 140.0e-3
    root_diameter_gear_m: float = 140.0e-3
    tooth_thickness_m: float = 4.64e-3        # circular, at the pitch circle (both gears)
    face_width_m: float = 20.0e-3
    center_distance_m: float = 150.0e-3
    tip_relief_m: float = 10.0e-6             # linear tip relief, both gears
    tip_relief_start: str = "pitch"          # relief starts at the pitch point
    half_backlash_m: float = 68.0e-6          # from the thinned teeth: (pi m/2 - t) cos(phi), derived
    youngs_modulus_pa: float = 207e9          # steel, assumed (not printed)
    poisson_ratio: float = 0.3

    def __post_init__(self):
        check_int("gear.teeth_pinion", self.teeth_pinion, 12, 400)
        check_int("gear.teeth_gear", self.teeth_gear, 12, 400)
        check_range("gear.module_m", self.module_m, 1e-4, 0.1, unit="m")
        check_range("gear.pressure_angle_deg", self.pressure_angle_deg, 10.0, 35.0, unit="deg")
        for name in ("outside_diameter_pinion_m", "outside_diameter_gear_m", "root_diameter_pinion_m",
                     "root_diameter_gear_m", "tooth_thickness_m", "face_width_m", "center_distance_m"):
            check_range(f"gear.{name}", getattr(self, name), 0.0, 10.0, lo_open=True, unit="m")
        check_range("gear.tip_relief_m", self.tip_relief_m, 0.0, 200e-6, unit="m")
        check_choice("gear.tip_relief_start", self.tip_relief_start, ("pitch",))
        check_range("gear.half_backlash_m", self.half_backlash_m, 0.0, 1e-3, unit="m")
        check_range("gear.youngs_modulus_pa", self.youngs_modulus_pa, 1e9, 1e12, unit="Pa")
        check_range("gear.poisson_ratio", self.poisson_ratio, 0.0, 0.5, hi_open=True)
        self._check_mesh()

    def _check_mesh(self):
        z1, z2, m = self.teeth_pinion, self.teeth_gear, self.module_m
        phi = math.radians(self.pressure_angle_deg)
        rb1, rb2 = 0.5 * m * z1 * math.cos(phi), 0.5 * m * z2 * math.cos(phi)
        ra1, ra2 = 0.5 * self.outside_diameter_pinion_m, 0.5 * self.outside_diameter_gear_m
        c = self.center_distance_m
        if ra1 <= rb1 or ra2 <= rb2:
            raise InputError("gear.outside_diameter_pinion_m" if ra1 <= rb1 else "gear.outside_diameter_gear_m",
                             2 * (ra1 if ra1 <= rb1 else ra2), "> base diameter", "no involute flank")
        if not (rb1 + rb2 < c < ra1 + ra2):
            raise InputError("gear.center_distance_m", c, f"({rb1 + rb2:g}, {ra1 + ra2:g}) m",
                             "between the sum of base radii and the sum of tip radii")
        loa = math.sqrt(c * c - (rb1 + rb2) ** 2)       # B1B2, tangent length between base circles
        reach1, reach2 = math.sqrt(ra1**2 - rb1**2), math.sqrt(ra2**2 - rb2**2)
        if reach2 > loa or reach1 > loa:
            raise InputError("gear.outside_diameter_gear_m" if reach2 > loa else "gear.outside_diameter_pinion_m",
                             2 * (ra2 if reach2 > loa else ra1), f"tip contact inside the line of action (<= {loa:g} m)",
                             "tip interference: contact beyond the base-circle tangent point")
        sap1 = math.hypot(rb1, loa - reach2)
        sap2 = math.hypot(rb2, loa - reach1)
        if sap1 < 0.5 * self.root_diameter_pinion_m or sap2 < 0.5 * self.root_diameter_gear_m:
            raise InputError("gear.root_diameter_pinion_m" if sap1 < 0.5 * self.root_diameter_pinion_m
                             else "gear.root_diameter_gear_m", None, "root circle below the start of active profile",
                             "tip interference with the root")
        pb = math.pi * m * math.cos(phi)
        cr = (reach1 + reach2 - loa) / pb
        if cr < 1.0:
            raise InputError("gear.outside_diameter_pinion_m", self.outside_diameter_pinion_m,
                             "a geometry with profile contact ratio >= 1", f"contact ratio {cr:.4f}")
        pitch_gap = 0.5 * math.pi * m - self.tooth_thickness_m
        if pitch_gap < 0:
            raise InputError("gear.tooth_thickness_m", self.tooth_thickness_m, f"<= pi m / 2 = {0.5 * math.pi * m:g} m",
                             "teeth thicker than the space leave no backlash")


@dataclass(frozen=True)
class MeshExcitation:
    """Table 2 (T1 = 340 N m): km(t) = k0 + sum kq cos(q wm t + phi_q), eps_s = sum eq cos(q wm t + psi_q).
    The cosine form is an assumption (DESIGN §1). Phase origin: a new pair enters at the SAP at t = 0."""
    k0_n_per_m: float = 32.867e7
    kq_n_per_m: tuple = (6.873e7, 4.339e7, 1.999e7)
    phi_rad: tuple = (0.761, 1.521, -0.859)
    eq_m: tuple = (2.327e-6, 0.008e-6, 0.256e-6)
    psi_rad: tuple = (0.760, 0.836, -0.840)
    source: str = "table2"       # "table2" (default) or "load_sharing" (computed from the tooth-pair model)

    def __post_init__(self):
        check_range("excitation.k0_n_per_m", self.k0_n_per_m, 0.0, 1e12, lo_open=True, unit="N/m")
        if not isinstance(self.kq_n_per_m, (tuple, list)):
            raise InputError("excitation.kq_n_per_m", self.kq_n_per_m, "a list of numbers (one per harmonic)")
        n = len(self.kq_n_per_m)
        for name in ("kq_n_per_m", "phi_rad", "eq_m", "psi_rad"):
            seq = getattr(self, name)
            if not isinstance(seq, (tuple, list)) or len(seq) != n:
                raise InputError(f"excitation.{name}", seq, f"a list of {n} numbers (one per harmonic)")
            object.__setattr__(self, name, tuple(float(check_range(f"excitation.{name}[{i}]", v)) for i, v in enumerate(seq)))
        if sum(abs(k) for k in self.kq_n_per_m) >= self.k0_n_per_m:
            raise InputError("excitation.kq_n_per_m", self.kq_n_per_m, f"sum of |kq| < k0 = {self.k0_n_per_m:g}",
                             "mesh stiffness must stay positive")
        check_choice("excitation.source", self.source, ("table2", "load_sharing"))


@dataclass(frozen=True)
class Supports:
    """Bearings and bodies (paper §3). m, J are not printed: m from the stated damping ratios
    (c = 2 zeta sqrt(k m), zeta 0.03 / 0.02) and J placing the mean-stiffness modes at 1450/3000 Hz."""
    m1_kg: float = 6.94
    m2_kg: float = 6.94
    j1_kg_m2: float = 0.01834
    j2_kg_m2: float = 0.01834
    ky1_n_per_m: float = 1.15e9
    ky2_n_per_m: float = 1.15e9
    cy1_ns_per_m: float = 5360.0
    cy2_ns_per_m: float = 5360.0
    kx1_n_per_m: float = 8.0e8
    kx2_n_per_m: float = 8.0e8
    cx1_ns_per_m: float = 2980.0
    cx2_ns_per_m: float = 2980.0
    ct1_nms_per_rad: float = 10.0
    ct2_nms_per_rad: float = 10.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith(("m", "j", "k")):
                check_range(f"supports.{f.name}", v, 0.0, 1e13, lo_open=True)
            else:
                check_range(f"supports.{f.name}", v, 0.0, 1e9)


@dataclass(frozen=True)
class LubricantState:
    """Lubricant constants at one temperature, as the EHL solver uses them (SI)."""
    temperature_c: float
    eta0_pa_s: float
    alpha_per_pa: float
    rho0_kg_m3: float
    eyring_stress_pa: float
    boundary_friction: float
    roelands_p0_pa: float
    kinematic_viscosity_cst: float


@dataclass(frozen=True)
class Lubricant:
    """Mil-L-23699 (polyol ester, 5 cSt at 100 C) estimates (DESIGN §1). Set eta0_pa_s or
    alpha_per_pa to override the temperature models; tau0 and alpha are the least certain inputs."""
    name: str = "Mil-L-23699"
    walther_t1_c: float = 40.0
    walther_nu1_cst: float = 25.0
    walther_t2_c: float = 100.0
    walther_nu2_cst: float = 5.1
    density_kg_m3: float = 970.0
    eyring_stress_pa: float = 5.0e6
    boundary_friction: float = 0.1
    roelands_p0_pa: float = lub.ROELANDS_P0_PA
    eta0_pa_s: float | None = None        # override: viscosity at the inlet temperature
    alpha_per_pa: float | None = None     # override: pressure-viscosity coefficient
    # alpha(T) when alpha_per_pa is unset: "ester_correlation" or the calibration "calibrated_cm100"
    # (core/lubricant.py says where each comes from)
    pressure_viscosity: str = "ester_correlation"
    min_temperature_c: float = 0.0        # validity of the Walther fit and ester correlation
    max_temperature_c: float = 150.0

    def __post_init__(self):
        check_range("lubricant.walther_nu1_cst", self.walther_nu1_cst, 0.5, 1e5, unit="cSt")
        check_range("lubricant.walther_nu2_cst", self.walther_nu2_cst, 0.5, 1e5, unit="cSt")
        check_range("lubricant.walther_t1_c", self.walther_t1_c, -50, 300, unit="C")
        check_range("lubricant.walther_t2_c", self.walther_t2_c, -50, 300, unit="C")
        if not (self.walther_t1_c < self.walther_t2_c and self.walther_nu1_cst > self.walther_nu2_cst):
            raise InputError("lubricant.walther_nu2_cst", self.walther_nu2_cst,
                             f"< walther_nu1_cst = {self.walther_nu1_cst} with walther_t2_c > walther_t1_c",
                             "viscosity must fall with temperature")
        check_range("lubricant.density_kg_m3", self.density_kg_m3, 500, 2000, unit="kg/m^3")
        check_range("lubricant.eyring_stress_pa", self.eyring_stress_pa, 1e5, 1e8, unit="Pa")
        check_range("lubricant.boundary_friction", self.boundary_friction, 0.0, 1.0)
        check_range("lubricant.roelands_p0_pa", self.roelands_p0_pa, 1e7, 1e10, lo_open=True, unit="Pa")
        if self.eta0_pa_s is not None:
            check_range("lubricant.eta0_pa_s", self.eta0_pa_s, 1e-4, 10.0, unit="Pa s")
        if self.alpha_per_pa is not None:
            check_range("lubricant.alpha_per_pa", self.alpha_per_pa, 1e-9, 1e-7, unit="1/Pa")
        check_choice("lubricant.pressure_viscosity", self.pressure_viscosity, lub.PRESSURE_VISCOSITY_MODELS)
        check_range("lubricant.min_temperature_c", self.min_temperature_c, -50, 300, unit="C")
        check_range("lubricant.max_temperature_c", self.max_temperature_c, self.min_temperature_c, 300, unit="C")

    def check_temperature(self, temperature_c: float, field_name: str = "operating.temperature_c") -> float:
        return check_range(field_name, temperature_c, self.min_temperature_c, self.max_temperature_c, unit="C")

    def kinematic_viscosity_cst(self, temperature_c: float) -> float:
        a, b = lub.walther_constants(self.walther_t1_c, self.walther_nu1_cst, self.walther_t2_c, self.walther_nu2_cst)
        return lub.walther_viscosity_cst(temperature_c, a, b)

    def at(self, temperature_c: float) -> LubricantState:
        """Constants at temperature_c [C] (validated against the model's range)."""
        t = self.check_temperature(temperature_c)
        nu = self.kinematic_viscosity_cst(t)
        eta0 = self.eta0_pa_s if self.eta0_pa_s is not None else nu * 1e-6 * self.density_kg_m3
        alpha = (self.alpha_per_pa if self.alpha_per_pa is not None
                 else lub.pressure_viscosity_per_pa(nu, self.pressure_viscosity))
        return LubricantState(t, eta0, alpha, self.density_kg_m3, self.eyring_stress_pa, self.boundary_friction,
                              self.roelands_p0_pa, nu)


@dataclass(frozen=True)
class Roughness:
    """Surface roughness along the profile of both teeth. kind: smooth | synthetic | file.
    synthetic: seeded ground-like profile with rms rq_m (spectrum in core/roughness.py);
    file: CSV (position_m, height_m) per surface, resampled to the EHL grid."""
    kind: str = "smooth"
    rq_m: float = 0.0
    seed: int = 2013
    correlation_length_m: float = 10e-6
    file_pinion: str = ""
    file_gear: str = ""

    def __post_init__(self):
        check_choice("roughness.kind", self.kind, ("smooth", "synthetic", "file"))
        check_range("roughness.rq_m", self.rq_m, 0.0, 5e-6, unit="m")
        check_int("roughness.seed", self.seed, 0, 2**32 - 1)
        check_range("roughness.correlation_length_m", self.correlation_length_m, 0.0, 1e-3, lo_open=True, unit="m")
        if self.kind == "synthetic" and self.rq_m <= 0:
            raise InputError("roughness.rq_m", self.rq_m, "(0, 5e-06] m for kind 'synthetic'")
        if self.kind == "file":
            for name in ("file_pinion", "file_gear"):
                p = getattr(self, name)
                if not p or not Path(p).is_file():
                    raise InputError(f"roughness.{name}", p, "an existing CSV file (position_m, height_m)")

    @staticmethod
    def from_rq(rq_m: float, seed: int = 2013) -> "Roughness":
        rq = check_range("roughness.rq_m", rq_m, 0.0, 5e-6, unit="m")
        return Roughness("smooth", 0.0, seed) if rq == 0 else Roughness("synthetic", rq, seed)


@dataclass(frozen=True)
class OperatingPoint:
    """Pinion torque T1 [N m], mesh frequency fm [Hz] (fm = Z1 w1 / 2 pi), inlet temperature [C]."""
    torque_nm: float = 340.0
    mesh_frequency_hz: float = 3000.0
    temperature_c: float = 90.0

    def __post_init__(self):
        check_range("operating.torque_nm", self.torque_nm, 0.0, 1e5, lo_open=True, unit="N m")
        check_range("operating.mesh_frequency_hz", self.mesh_frequency_hz, 1.0, 1e5, unit="Hz")
        # the lubricant model's range is checked by Config (it depends on the lubricant section)
        check_range("operating.temperature_c", self.temperature_c, -273.15, None, unit="C")


@dataclass(frozen=True)
class DynamicsOptions:
    positions_per_cycle: int = 256        # fixed grid of mesh positions over one mesh cycle
    harmonics: int = 10                    # Q in the paper's rms definition
    tolerance: float = 1e-10               # periodic steady state (relative), far below the 1e-5 coupling
    # Sign of the friction forcing in the x equations (11c, 11f): "printed" = as in the paper;
    # "consistent" = the sign the paper's own cm terms imply (virtual work with Eq. 4), see core/dynamics.py.
    friction_x_forcing: str = "printed"

    def __post_init__(self):
        check_choice("dynamics.friction_x_forcing", self.friction_x_forcing, ("printed", "consistent"))
        check_int("dynamics.positions_per_cycle", self.positions_per_cycle, 16, 65536)
        check_int("dynamics.harmonics", self.harmonics, 1, 100)
        check_range("dynamics.tolerance", self.tolerance, 1e-15, 1e-6)


EHL_GRID_POINTS_MAX = 16384      # one limit for ehl.grid_points and `tribodyn ehl --grid-points`


@dataclass(frozen=True)
class EHLOptions:
    grid_points: int = 1024               # uniform grid on -2.5 amax <= x <= 1.5 amax
    max_dx_m: float = 1.0e-6              # roughness traces resolved (dx <= 1 um by default when rough)
    friction_form: str = "paper"          # "paper": eta*/h Couette (Eq. 7-8, defines cm); "eyring": tau0 asinh
    steps_per_engagement: int = 0         # 0: rule-based (rough: rough_cells_per_step cells a step)
    # rough time-step rule dt = c dx / max|u|: c = 2 is closer to the converged Fs than 1 and cheaper,
    # 4 moves the roughness too far a step (docs/ehl.md, docs/performance.md)
    rough_cells_per_step: float = 2.0
    # Newton steps: "dense" LU, "krylov" (banded-preconditioned GMRES), "reuse" (rough: the last dense LU
    # preconditions GMRES), "distributive" (rough: GMRES preconditioned with the distributive band,
    # core/ehl/distributive.py), "auto" by N and the complementarity (core/ehl/solver.py)
    linear_solver: str = "auto"
    # cavitation and asperity contact: "fischer_burmeister" (mass-conserving JFO cavitation, contacts
    # closed to h_c, one semismooth system), "active_set" (Reynolds cavitation condition, Hu & Zhu's
    # reduced equation in contacts), "auto": fischer_burmeister for rough surfaces, active_set smooth
    complementarity: str = "auto"
    # Fischer-Burmeister: a face passes pressure flow in proportion to the openness of its nodes, a
    # smoothstep from 0 at the contact film h_c to 1 at (1 + w) h_c; w in contact films (docs/ehl.md,
    # "Cavitation and asperity contact": rough Fs and the asperity load depend on it at the default grid)
    contact_open_width: float = 2.0

    def __post_init__(self):
        check_int("ehl.grid_points", self.grid_points, 64, EHL_GRID_POINTS_MAX)
        check_range("ehl.max_dx_m", self.max_dx_m, 1e-8, 1e-4, unit="m")
        check_choice("ehl.friction_form", self.friction_form, ("paper", "eyring"))
        check_int("ehl.steps_per_engagement", self.steps_per_engagement, 0, 10**6)
        check_range("ehl.rough_cells_per_step", self.rough_cells_per_step, 0.25, 8.0)
        check_choice("ehl.linear_solver", self.linear_solver, ("auto", "dense", "krylov", "reuse", "distributive"))
        check_choice("ehl.complementarity", self.complementarity, ("auto", "active_set", "fischer_burmeister"))
        check_range("ehl.contact_open_width", self.contact_open_width, 0.1, 10.0)


@dataclass(frozen=True)
class CouplingOptions:
    tolerance: float = 1e-5               # Eq. 12 e
    max_iterations: int = 30
    relaxation: float = 1.0               # 1 = none
    acceleration: str = "auto"            # "none": the paper's fixed-point loop; "anderson"; "auto": plain, Anderson once it contracts slowly (core.coupling)
    anderson_depth: int = 2               # previous feedbacks the Anderson step combines

    def __post_init__(self):
        check_range("coupling.tolerance", self.tolerance, 1e-12, 1e-1)
        check_int("coupling.max_iterations", self.max_iterations, 1, 1000)
        check_range("coupling.relaxation", self.relaxation, 0.0, 1.0, lo_open=True)
        check_choice("coupling.acceleration", self.acceleration, ("auto", "none", "anderson"))
        check_int("coupling.anderson_depth", self.anderson_depth, 1, 10)


SECTIONS = {
    "gear": GearPair, "excitation": MeshExcitation, "supports": Supports, "lubricant": Lubricant,
    "roughness": Roughness, "operating": OperatingPoint, "dynamics": DynamicsOptions, "ehl": EHLOptions,
    "coupling": CouplingOptions,
}


@dataclass(frozen=True)
class Config:
    gear: GearPair = field(default_factory=GearPair)
    excitation: MeshExcitation = field(default_factory=MeshExcitation)
    supports: Supports = field(default_factory=Supports)
    lubricant: Lubricant = field(default_factory=Lubricant)
    roughness: Roughness = field(default_factory=Roughness)
    operating: OperatingPoint = field(default_factory=OperatingPoint)
    dynamics: DynamicsOptions = field(default_factory=DynamicsOptions)
    ehl: EHLOptions = field(default_factory=EHLOptions)
    coupling: CouplingOptions = field(default_factory=CouplingOptions)

    def __post_init__(self):
        self.lubricant.check_temperature(self.operating.temperature_c)

    def lubricant_state(self) -> LubricantState:
        return self.lubricant.at(self.operating.temperature_c)

    def to_dict(self) -> dict:
        return {name: {k: (list(v) if isinstance(v, tuple) else v)
                       for k, v in dataclasses.asdict(getattr(self, name)).items()} for name in SECTIONS}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def replace(self, **sections) -> "Config":
        return dataclasses.replace(self, **sections)

    def replace_path(self, dotted: str, value) -> "Config":
        """Config with `section.key` set to value (validated)."""
        return config_from_dict(_merge(self.to_dict(), {dotted.split(".")[0]: {dotted.split(".", 1)[1]: value}}))


def _merge(base: dict, over: dict) -> dict:
    out = {k: dict(v) for k, v in base.items()}
    for k, v in over.items():
        out.setdefault(k, {}).update(v)
    return out


def config_from_dict(data: dict, source: str = "config") -> Config:
    """Build a Config from nested dicts, rejecting unknown sections and keys by name."""
    if not isinstance(data, dict):
        raise InputError(source, type(data).__name__, "a table of sections")
    built = {}
    for sec, values in data.items():
        if sec not in SECTIONS:
            raise InputError(sec, "(section)", "one of the sections " + ", ".join(SECTIONS))
        cls = SECTIONS[sec]
        if not isinstance(values, dict):
            raise InputError(sec, values, "a table of keys")
        known = {f.name: f for f in fields(cls)}
        kwargs = {}
        for k, v in values.items():
            if k not in known:
                raise InputError(f"{sec}.{k}", v, "one of the keys " + ", ".join(known))
            default = known[k].default
            if isinstance(default, tuple) and isinstance(v, list):
                v = tuple(v)
            if isinstance(default, str) and not isinstance(v, str):
                raise InputError(f"{sec}.{k}", v, "a string")
            kwargs[k] = v
        try:
            built[sec] = cls(**kwargs)
        except TypeError as exc:  # e.g. a number compared with a string
            raise InputError(sec, values, "values of the documented types", str(exc)) from None
    return Config(**built)


def load_config(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Read a TOML file (sections as in Config) and apply {dotted_key: value} overrides."""
    data: dict = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise InputError("--config", str(p), "an existing TOML file")
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise InputError("--config", str(p), "valid TOML", f"{p}: {exc}") from None
        except UnicodeDecodeError:
            raise InputError("--config", str(p), "a UTF-8 TOML text file") from None
    for dotted, value in (overrides or {}).items():
        sec, key = dotted.split(".", 1)
        data.setdefault(sec, {})[key] = value
    return config_from_dict(data, source=str(path or "config"))


def parse_override(item: str, option: str = "--set") -> tuple[str, object]:
    """One `SECTION.KEY=VALUE` override -> (dotted key, value); the value is parsed as JSON, else kept
    as a string. The same rules for the CLI's --set and the dynamics node's `overrides` parameter."""
    if not isinstance(item, str) or "=" not in item or "." not in item.split("=", 1)[0]:
        raise InputError(option, item, "SECTION.KEY=VALUE")
    key, raw = item.split("=", 1)
    try:
        val = json.loads(raw)
    except json.JSONDecodeError:
        val = raw
    return key, val


# the operating-point shortcuts (CLI options, node parameters) and the config keys they set
OPERATING_SHORTCUTS = {"mesh_frequency_hz": "operating.mesh_frequency_hz", "temperature_c": "operating.temperature_c",
                       "torque_nm": "operating.torque_nm"}


def config_from_options(path: str | Path | None = None, sets=(), *, mesh_frequency_hz=None, temperature_c=None,
                        torque_nm=None, rq_um=None, names: dict | None = None, set_option: str = "--set") -> Config:
    """The run's Config from a TOML file, `SECTION.KEY=VALUE` overrides and the operating-point
    shortcuts (None: from the file / the paper's example); Rq (um) replaces the roughness section.
    names maps a shortcut (mesh_frequency_hz, temperature_c, torque_nm, rq_um) to the name the user
    typed (a CLI option), so that an error names it; by default the shortcut's own name."""
    names = names or {}
    overrides = dict(parse_override(s, set_option) for s in sets or ())
    given = {k: v for k, v in (("mesh_frequency_hz", mesh_frequency_hz), ("temperature_c", temperature_c),
                               ("torque_nm", torque_nm)) if v is not None}
    for k, v in given.items():
        overrides[OPERATING_SHORTCUTS[k]] = v
    try:
        cfg = load_config(path, overrides)
    except InputError as exc:
        for k in given:      # name what the user typed, not only the config key
            if exc.field == OPERATING_SHORTCUTS[k]:
                raise InputError(names.get(k, k), exc.value, exc.allowed, exc.why) from None
        # a key checked against another (lubricant.min/max_temperature_c, excitation's harmonic lists):
        # the error falls on the other one; name the one that was set
        section = exc.field.split(".", 1)[0]
        culprits = [key for key in overrides if key.split(".", 1)[0] == section and key != exc.field]
        if exc.field not in overrides and culprits:
            key = culprits[-1]
            raise InputError(f"{set_option} {key}", overrides[key], f"a value consistent with {exc.field}",
                             str(exc)) from None
        raise
    if rq_um is not None:
        rq = check_range(names.get("rq_um", "rq_um"), rq_um, 0.0, 5.0, unit="um")
        cfg = cfg.replace(roughness=Roughness.from_rq(rq * 1e-6, cfg.roughness.seed))
    return cfg
