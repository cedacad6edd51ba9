"""Verification of the mixed EHL line-contact solver (core/ehl/).

Small grids (N = 128-512) and short engagement windows keep the file fast; the full-resolution
cases live in bench/bench_ehl.py. Every tolerance is stated with its reason next to the assert.
"""
from __future__ import annotations

import copy
import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from tribodyn.core import ehl, hertz
from tribodyn.core.ehl import fields as fd
from tribodyn.core.ehl import fischer_burmeister as fbm
from tribodyn.core.ehl import kernels as kern
from tribodyn.core.ehl.grid import DENSE_DEFLECTION_MAX_N
from tribodyn.core.ehl.gmres import fb_operator
from tribodyn.core.ehl.solver import StepSolver
from tribodyn.core.ehl.tuning import EHLTuning
from tribodyn.core import roughness as rgh
from tribodyn.core.config import Config, EHLOptions, GearPair, Roughness
from tribodyn.core.errors import ConvergenceError, InputError
from tribodyn.core.exchange import PairKinematics, PairLubrication

from ehl_reference import fb_jacobian_dense, fb_system_reference, friction_forces_reference

GEAR = GearPair()
EP = hertz.effective_modulus(GEAR.youngs_modulus_pa, GEAR.poisson_ratio)


def lub_at(temperature_c: float):
    return Config().replace_path("operating.temperature_c", temperature_c).lubricant_state()


LUB90 = lub_at(90.0)
LUB30 = lub_at(30.0)


# ---------------------------------------------------------------------------------------------
# elasticity and Hertz

def test_dcfft_deflection_equals_dense_product():
    grid = ehl.Grid(2e-4, 300, EP)
    p = np.random.default_rng(3).random(300) * 1e9
    dense = grid.dense @ p
    # DC-FFT is exact for the Toeplitz product up to round-off (Liu, Wang & Liu 2000)
    assert np.max(np.abs(grid.deflect(p) - dense)) <= 1e-10 * np.max(np.abs(dense))


def test_hertz_pressure_flattens_the_gap():
    w, r = 2.4e5, 12.8e-3
    a = float(hertz.half_width(w, r, EP))
    grid = ehl.Grid(a, 512, EP)
    p = hertz.pressure_distribution(grid.x, w, r, EP)
    gap = grid.x**2 / (2 * r) + grid.deflect(p)
    inside = np.abs(grid.x) < 0.8 * a
    # Hertz theory: the deformed gap is flat inside the contact; the piecewise-constant
    # discretisation leaves O(dx/a) ~ 1 % of the undeformed gap a^2/2R at the edges
    assert np.ptp(gap[inside]) < 0.01 * a * a / (2 * r)
    assert abs(grid.dx * p.sum() - w) < 1e-3 * w


def test_dry_limit_gives_hertz_pressure():
    w, r = 4.0e5, 12.8e-3
    res = ehl.solve_steady_smooth(w, r, 0.01, 0.0, LUB90, GEAR, EHLOptions(grid_points=256))
    a, ph = res.hertz_half_width_m, res.hertz_pressure_pa
    x = res.x_m
    ref = hertz.pressure_distribution(x, w, r, EP)
    inside = np.abs(x) < 0.9 * a
    # very low speed: the film is below the contact film everywhere, the solution is the dry
    # elastic contact; 3 % of p_H allows the O(dx) error of the discrete edges
    assert np.max(np.abs(res.p_pa[inside] - ref[inside])) < 0.03 * ph
    assert abs(res.p_max_pa / ph - 1) < 0.03
    assert res.h_min_m <= ehl.CONTACT_FILM_M * 1.5


# ---------------------------------------------------------------------------------------------
# smooth steady films

# the films against Pan-Hamrock and Dowson-Higginson, from a start far from them: test_ehl_references.py


def test_petrusevich_spike_and_outlet_constriction():
    w, r = 2.4e5, 12.8e-3
    res = ehl.solve_steady_smooth(w, r, 10.0, 0.0, LUB30, GEAR, EHLOptions(grid_points=512))
    a = res.hertz_half_width_m
    x, p, h = res.x_m / a, res.p_pa, res.h_m
    p0 = np.interp(0.0, x, p)
    zone = (x > 0.4) & (x < 1.0)
    ispike = np.argmax(np.where(zone, p, 0.0))
    # the spike: a pressure maximum near the outlet clearly above the central (Hertz-like) pressure
    assert 0.4 < x[ispike] < 1.0
    assert p[ispike] > 1.05 * p0
    assert p[ispike] > p[ispike - 3] and p[ispike] > p[ispike + 3]
    # the constriction: the minimum film sits at the outlet, well below the central film
    press = p > 0
    imin = np.argmin(np.where(press, h, np.inf))
    assert x[imin] > 0.5
    # (Pan-Hamrock gives h_min / h_c = 0.89 here; the Roelands fluid gives a shallower 0.92)
    assert res.h_min_m < 0.95 * res.h_central_m


def test_steady_friction_rises_with_sliding_and_eyring_form_is_larger():
    r, w = 12.8e-3, 2.4e5
    mus = [ehl.solve_steady_smooth(w, r, 10.0, sr, LUB90, GEAR, EHLOptions(grid_points=256)).friction_coefficient
           for sr in (0.0, 0.1, 0.5)]
    assert mus[0] < mus[1] < mus[2]
    ey = ehl.solve_steady_smooth(w, r, 10.0, 0.5, LUB90, GEAR,
                                 EHLOptions(grid_points=256, friction_form="eyring")).friction_coefficient
    # DESIGN §1: tanh(asinh(s)) <= asinh(s): the printed (tangent-viscosity) form gives less traction
    assert ey > mus[2]


# ---------------------------------------------------------------------------------------------
# transient engagement

def small_opts(**kw):
    return EHLOptions(**{"grid_points": 128, "steps_per_engagement": 40, **kw})


@pytest.fixture(scope="module")
def smooth_run():
    kin = ehl.example_kinematics(3000.0)
    return kin, ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(), snapshots=3)


def test_engagement_outputs_and_load_balance(smooth_run):
    kin, res = smooth_run
    n = res.time_s.shape[0]
    assert n == 41 and res.in_contact.all()
    # issue 4: load balance to 1e-6 every step (the Newton iteration stops at 1e-7)
    assert np.max(res.load_balance_error) < 1e-6
    assert np.all(res.mesh_damping_ns_per_m > 0)
    assert np.all(np.isfinite(res.h_min_m)) and np.all(res.h_min_m > 0)
    assert res.friction_form == "paper"
    assert res.snapshot_p_pa.shape == (3, res.grid_points)
    # Fs follows the sliding (u2 - u1): pinion faster before the pitch point -> Fs > 0 (u2 > u1?)
    s = res.engagement_position
    us = np.interp(s, kin.engagement_position, kin.u2_kinematic_m_s - kin.u1_kinematic_m_s)
    far = np.abs(us) > 1.0
    assert np.all(np.sign(res.sliding_friction_n[far]) == np.sign(us[far]))


def test_fs_flips_across_pitch_and_cm_peaks_in_single_contact(smooth_run):
    kin, res = smooth_run
    s = res.engagement_position
    i_pitch = np.argmin(np.abs(np.interp(s, kin.engagement_position, kin.u1_m_s - kin.u2_m_s)))
    assert np.sign(res.sliding_friction_n[2]) == -np.sign(res.sliding_friction_n[-3])
    cm = res.mesh_damping_ns_per_m
    # cm highest at the pitch point (us = 0, no shear thinning) and lowest at the ends
    assert abs(np.argmax(cm) - i_pitch) <= 3
    assert cm[0] < cm.max() / 2 and cm[-1] < cm.max() / 2


def test_eq10_decomposition_and_friction_power():
    kin = ehl.example_kinematics(3000.0, points=41)
    # vibratory surface velocities (Eq. 4): the instantaneous speeds differ from the kinematic ones
    dv1 = 0.05 * np.sin(2 * np.pi * kin.engagement_position)
    dv2 = -0.03 * np.cos(2 * np.pi * kin.engagement_position)
    kin = dataclasses.replace(kin, u1_m_s=kin.u1_kinematic_m_s + dv1, u2_m_s=kin.u2_kinematic_m_s + dv2)
    res = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=20))
    t = res.time_s
    u1 = np.interp(t, kin.time_s, kin.u1_m_s)
    u2 = np.interp(t, kin.time_s, kin.u2_m_s)
    u1k = np.interp(t, kin.time_s, kin.u1_kinematic_m_s)
    u2k = np.interp(t, kin.time_s, kin.u2_kinematic_m_s)
    vib = (u2 - u2k) - (u1 - u1k)
    cm, fs, fr = res.mesh_damping_ns_per_m, res.sliding_friction_n, res.rolling_friction_n
    scale = np.abs(res.f1_n).max()
    # Eq. 10a and 10b (read F2 = cm[...] + Fs + Fr) hold exactly for the paper form (round-off)
    assert np.max(np.abs(res.f1_n - (cm * vib + fs - fr))) < 1e-9 * scale
    assert np.max(np.abs(res.f2_n - (cm * vib + fs + fr))) < 1e-9 * scale
    # friction power: sum over the grid of surface shear times surface speed equals the power
    # from Fs, Fr, cm and the velocities, P = (cm vib + Fs)(u2 - u1) + Fr (u1 + u2)
    p_forces = (cm * vib + fs) * (u2 - u1) + fr * (u1 + u2)
    assert np.max(np.abs(res.friction_power_w - p_forces)) < 1e-9 * np.abs(res.friction_power_w).max()


def test_viscous_dissipation_equals_surface_work_in_steady_sliding():
    # physics behind the friction-power identity: in a steady incompressible-like film the viscous
    # dissipation int [eta* us^2 / h + h^3 p'^2 / (12 eta*)] dx equals the work of the surface shear
    # F2 u2 - F1 u1 (the difference is int q dp/dx, zero for constant flow q)
    w, r, ur, sr = 2.4e5, 12.8e-3, 10.0, 0.4
    opts = EHLOptions(grid_points=512)
    res = ehl.solve_steady_smooth(w, r, ur, sr, LUB90, GEAR, opts)
    lb = fd.Lub.of(LUB90)
    us = sr * ur
    u1, u2 = ur + us / 2, ur - us / 2
    p, h, dx = res.p_pa, res.h_m, res.dx_m
    eta, _ = lb.eta(p)
    etas = eta / np.sqrt(1 + (eta * abs(us) / (lb.tau0 * h)) ** 2)
    dpdx = np.gradient(p, dx)
    diss = dx * np.sum(etas * us**2 / h + h**3 * dpdx**2 / (12 * etas))
    tv1 = etas * (u2 - u1) / h - h / 2 * dpdx
    tv2 = etas * (u2 - u1) / h + h / 2 * dpdx
    work = dx * np.sum(tv2 * u2 - tv1 * u1)
    # compressibility (Dowson-Higginson, ~ 8 % density change) makes q vary through the contact:
    # 3 % tolerance
    assert abs(diss / work - 1) < 0.03


def test_mass_conservation_in_transient_squeeze():
    # a fast load rise (the pair taking over the load) squeezes the film; discrete mass balance over
    # the pressurised zone: d/dt int rho h dx = q(inlet) - q(end of the pressurised zone)
    s = np.linspace(0.0, 0.1, 21)
    base = ehl.example_kinematics(3000.0, window=(0.0, 0.1), points=21)
    load = 1500.0 + 3000.0 * np.clip((s - 0.02) / 0.05, 0, 1)
    kin = dataclasses.replace(base, load_n=load)
    n_steps = 30
    res = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, EHLOptions(grid_points=192, steps_per_engagement=n_steps),
                               snapshots=n_steps + 1)
    lb = fd.Lub.of(LUB90)
    x, dx, dt = res.x_m, res.dx_m, res.dt_s
    t = res.time_s
    u1 = np.interp(t, kin.time_s, kin.u1_m_s)
    u2 = np.interp(t, kin.time_s, kin.u2_m_s)
    worst = 0.0
    for k in range(1, n_steps + 1):
        p, h = res.snapshot_p_pa[k], res.snapshot_h_m[k]
        pold, hold = res.snapshot_p_pa[k - 1], res.snapshot_h_m[k - 1]
        rho = lb.rho(p)[0]
        m = rho * h
        # mass per area held at the previous time: full film where pressurised, the film carried
        # through the outlet cavitation (Reynolds condition) where it was cavitated
        def carried(pp, hh):
            r = lb.rho(pp)[0]
            return kern.carried_mass(r * hh, r * ehl.CONTACT_FILM_M, pp <= 0)
        mold = carried(pold, hold)
        if k >= 2:   # BDF2 squeeze term from the second step on: (3 m - 4 m_old + m_old2) / (2 dt)
            mold2 = carried(res.snapshot_p_pa[k - 2], res.snapshot_h_m[k - 2])
            mold = (4.0 * mold - mold2) / 3.0
        eta = lb.eta(p)[0]
        us = u1[k] - u2[k]
        ur = 0.5 * (u1[k] + u2[k])
        etas = eta / np.sqrt(1 + (eta * abs(us) / (lb.tau0 * h)) ** 2)
        f = rho * (h**3 - ehl.CONTACT_FILM_M**3) / (12 * etas)
        # the pressurised zone around x = 0 (from the inlet, where the squeeze drives fluid back
        # out, to the outlet cavitation)
        c = b = int(np.argmin(np.abs(x)))
        while p[c + 1] > 0:
            c += 1
        while b > 1 and p[b - 1] > 0:
            b -= 1
        def face(i):   # the solver's face coefficient at i + 1/2 (arithmetic mean, fields.faces)
            return 0.5 * (f[i] + f[i + 1])
        q_in = ur * m[b - 1] - face(b - 1) * (p[b] - p[b - 1]) / dx
        q_out = ur * m[c] - face(c) * (p[c + 1] - p[c]) / dx
        storage = dx * np.sum(m[b:c + 1] - mold[b:c + 1]) / dt * (1.5 if k >= 2 else 1.0)
        flux = abs(ur * m[c]) + abs(q_in) + abs(storage)
        worst = max(worst, abs(storage + q_out - q_in) / flux)
    # the scheme is conservative: the balance closes to the Newton tolerance (1e-7 p_H per node)
    assert worst < 1e-4


def test_time_and_grid_refinement_proxy():
    # small proxy of the convergence study (bench/bench_ehl.py runs the full one): doubling N and
    # halving dt on a smooth engagement window changes h_min, Fs and cm by < 1 %
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.40), points=21)
    a = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, EHLOptions(grid_points=256, steps_per_engagement=10))
    b = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, EHLOptions(grid_points=512, steps_per_engagement=20))
    for name in ("h_min_m", "sliding_friction_n", "mesh_damping_ns_per_m"):
        va, vb = getattr(a, name)[-1], getattr(b, name)[-1]
        assert abs(va / vb - 1) < 0.01, name


def test_tooth_separation_steps_are_zero_not_failures():
    kin = ehl.example_kinematics(3000.0, points=81)
    load = kin.load_n.copy()
    load[30:40] = 0.0
    kin = dataclasses.replace(kin, load_n=load)
    res = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts())
    off = ~res.in_contact
    assert off.any() and res.in_contact[0] and res.in_contact[-1]
    for arr in (res.mesh_damping_ns_per_m, res.sliding_friction_n, res.rolling_friction_n):
        assert np.all(arr[off] == 0.0)
    assert np.all(np.isnan(res.h_min_m[off]))
    assert np.max(res.load_balance_error[res.in_contact]) < 1e-6


def test_to_lubrication_resamples_onto_the_dynamics_grid(smooth_run):
    kin, res = smooth_run
    s = np.linspace(0.0, 1.7547, 57)
    lubr = res.to_lubrication(s)
    assert isinstance(lubr, PairLubrication)
    assert np.allclose(lubr.mesh_damping_ns_per_m, np.interp(s, res.engagement_position, res.mesh_damping_ns_per_m))
    cm, fs, fr = lubr.at(np.array([-0.1, 2.0]))
    assert np.all(cm == 0) and np.all(fs == 0)


ONE_NEWTON = EHLTuning(max_newton=1)


def test_failed_solve_raises_convergence_error():
    kin = ehl.example_kinematics(3000.0, points=21)
    with pytest.raises(ConvergenceError) as info:
        ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=5), tuning=ONE_NEWTON)
    assert "time step" in info.value.where and "t = " in info.value.where
    assert info.value.residual > 0


class KrylovFails(StepSolver):
    """Every Krylov step after the steady start fails."""
    def solve(self, p, h0, st, where, *a, **k):
        if k.get("krylov", self.krylov_newton) and "steady" not in where:
            raise ConvergenceError(where, 1.0, "forced")
        return super().solve(p, h0, st, where, *a, **k)


def first_attempts_fail(forced, unsplit_only=True):
    """A StepSolver whose first solve of each step named in `forced` (a prefix or suffix of its label)
    fails; the set empties as they are used."""
    class FirstAttemptFails(StepSolver):
        def solve(self, p, h0, st, where, *a, **k):
            if unsplit_only:
                key = next((f for f in forced if where.startswith(f) and "substep" not in where
                            and "after split" not in where), None)
            else:
                key = next((f for f in forced if where.endswith(f)), None)
            if key is not None:
                forced.discard(key)
                raise ConvergenceError(where, 1.0, "forced")
            return super().solve(p, h0, st, where, *a, **k)
    return FirstAttemptFails


def test_a_step_failing_with_every_split_is_retried_with_the_other_linear_solver():
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.33), points=11)
    ref = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(linear_solver="dense"))
    r = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(linear_solver="krylov"), step_solver=KrylovFails)
    assert any("solved with the other" in n for n in r.notes), r.notes
    # the steps after the (Krylov) start are the dense path's: same equations, same start
    np.testing.assert_allclose(r.mesh_damping_ns_per_m, ref.mesh_damping_ns_per_m, rtol=1e-4)
    # and when both fail, the error says so
    with pytest.raises(ConvergenceError, match="both linear solvers"):
        ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(linear_solver="krylov"), tuning=ONE_NEWTON,
                             step_solver=KrylovFails)


def test_a_split_step_ends_on_its_own_unsplit_equations():
    # whether a step needed substeps must not change its result: the substeps (backward Euler) only
    # lead the Newton iteration to the step's own BDF2 equations (measured without this: a 1e-8 load
    # change that made one rough step split changed Fs by 23 % there)
    kin = ehl.example_kinematics(1450.0, window=(0.0, 0.2), points=11)
    opts = small_opts(linear_solver="dense", steps_per_engagement=60)
    ref = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, opts)
    forced = {"time step 5 ", "time step 9 "}
    r = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, opts, step_solver=first_attempts_fail(forced))
    assert list(np.nonzero(r.step_splits)[0]) == [5, 9] and not forced
    assert not any("backward-Euler" in n for n in r.notes), r.notes
    # same discrete equations as the unsplit run, solved to the Newton tolerance (1e-7 p_H)
    for name in ("mesh_damping_ns_per_m", "sliding_friction_n", "p_max_pa", "h_central_m"):
        np.testing.assert_allclose(getattr(r, name), getattr(ref, name), rtol=1e-5, err_msg=name)
    # without the final unsplit solve the split steps keep a first-order squeeze term: different
    forced.update({"time step 5 ", "time step 9 "})
    r1 = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, opts, step_solver=first_attempts_fail(forced),
                              tuning=EHLTuning(polish_splits=False))
    assert np.abs(r1.h_central_m - ref.h_central_m).max() > 100 * np.abs(r.h_central_m - ref.h_central_m).max()


def test_a_split_roughness_ramp_pseudo_step_ends_on_its_own_equations():
    # the ramp that fades the roughness in at the start of contact: a pseudo-step that needed
    # substeps must give the same engagement (measured without the final unsplit solve: the first
    # steps' Fs moved by up to 14 % at N = 1024, Rq 0.66 um, with the split pattern)
    ref = window_run(LUB90, 0.3e-6)
    forced = {"(roughness ramp to 0.300)", "(roughness ramp to 0.700)"}
    r = window_run(LUB90, 0.3e-6, step_solver=first_attempts_fail(forced, unsplit_only=False))
    assert not forced
    # measured 2.6e-12 of the Fs peak (the Newton tolerance is 1e-7 p_H); asserted 1e-6 of each peak
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "p_max_pa"):
        a, b = getattr(r, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b)), name
    # without the unsplit solve the split pseudo-steps' finer squeeze steps change the start
    # (measured: Fs by 2.0e-3 of its peak on this window)
    forced.update({"(roughness ramp to 0.300)", "(roughness ramp to 0.700)"})
    r1 = window_run(LUB90, 0.3e-6, step_solver=first_attempts_fail(forced, unsplit_only=False),
                    tuning=EHLTuning(polish_splits=False))
    d1 = np.max(np.abs(r1.sliding_friction_n - ref.sliding_friction_n))
    assert d1 > 100 * np.max(np.abs(r.sliding_friction_n - ref.sliding_friction_n)), d1


@pytest.mark.parametrize("args,field,allowed", [
    ((-1.0, 0.01, 10.0, 0.0), "load_per_width_n_per_m", "(0, 1e+08] N/m"),
    ((2.4e5, 0.0, 10.0, 0.0), "radius_m", "(0, 10] m"),
    ((2.4e5, 0.01, float("nan"), 0.0), "rolling_speed_m_s", "a finite number in (0, 1000] m/s"),
    ((2.4e5, 0.01, 10.0, 2.0), "slide_roll", "(-2, 2)")])
def test_bad_steady_inputs_name_the_field_and_range(args, field, allowed):
    with pytest.raises(InputError) as err:
        ehl.solve_steady_smooth(*args, LUB90, GEAR, EHLOptions())
    assert err.value.field == field and err.value.allowed == allowed
    assert str(err.value).startswith(f"{field} = ") and allowed in str(err.value)


def test_backward_rolling_engagement_is_refused_by_name():
    kin = ehl.example_kinematics(3000.0, points=11)
    back = dataclasses.replace(kin, u1_m_s=-kin.u1_m_s, u2_m_s=-kin.u2_m_s)
    with pytest.raises(InputError) as err:
        ehl.solve_engagement(back, LUB90, Roughness(), GEAR, small_opts())
    assert err.value.field == "u1_m_s/u2_m_s" and "rolling speed (u1 + u2)/2 > 0 m/s" in str(err.value)
    assert err.value.value == pytest.approx(-0.5 * (kin.u1_m_s + kin.u2_m_s).max())


# ---------------------------------------------------------------------------------------------
# roughness and temperature (short engagement windows in double contact, with sliding)

WINDOW = (0.30, 0.305)
# The rough windows below run on 3 um cells at one cell a step (rough_cells_per_step 1, not the
# default 2): the Newton counts and sizes their comments quote were measured so
WINDOW_OPTS = EHLOptions(grid_points=256, max_dx_m=3e-6, rough_cells_per_step=1.0)


def window_run(lub, rq_m, window=WINDOW, load_scale=1.0, snapshots=0, **kw):
    kin = ehl.example_kinematics(3000.0, window=window, points=11)
    kin = dataclasses.replace(kin, load_n=kin.load_n * load_scale)
    return ehl.solve_engagement(kin, lub, Roughness.from_rq(rq_m), GEAR, WINDOW_OPTS, snapshots=snapshots, **kw)


@pytest.fixture(scope="module")
def rough_runs():
    return {
        ("90", 0.0): window_run(LUB90, 0.0),
        ("90", 0.1): window_run(LUB90, 0.1e-6),
        ("90", 0.3): window_run(LUB90, 0.3e-6),
        ("30", 0.3): window_run(LUB30, 0.3e-6),
    }


def test_rough_steps_follow_the_rule_and_balance_the_load(rough_runs):
    r = rough_runs[("90", 0.3)]
    kin = ehl.example_kinematics(3000.0, window=WINDOW, points=11)
    umax = max(kin.u1_m_s.max(), kin.u2_m_s.max())
    # rule: the faster roughness advances at most rough_cells_per_step cells a step (1 in these windows)
    assert r.dt_s * umax <= WINDOW_OPTS.rough_cells_per_step * r.dx_m * (1 + 1e-9)
    assert np.max(r.load_balance_error) < 1e-6
    assert r.dx_m <= 3e-6


def test_roughness_raises_fs_and_cm_at_90c(rough_runs):
    smooth, mild, rough = rough_runs[("90", 0.0)], rough_runs[("90", 0.1)], rough_runs[("90", 0.3)]
    fs = lambda r: np.mean(np.abs(r.sliding_friction_n))  # noqa: E731
    cm = lambda r: np.mean(r.mesh_damping_ns_per_m)  # noqa: E731
    # the asperities thin the local film (micro-EHL): more viscous shear and damping. Measured
    # (N = 256): +40 % for cm and Fs at Rq 0.3 um, +15-40 % at 0.1 um; asserted: 5 % and 20 %
    assert fs(mild) > 1.05 * fs(smooth) and cm(mild) > 1.05 * cm(smooth)
    assert fs(rough) > 1.2 * fs(smooth) and cm(rough) > 1.2 * cm(smooth)
    assert np.nanmin(rough.h_min_m) < 0.3 * np.nanmin(smooth.h_min_m)
    assert rough.p_max_pa.max() > 5 * smooth.p_max_pa.max()
    assert smooth.asperity_load_fraction.max() == 0.0


def test_cool_oil_thickens_film_and_lowers_asperity_load(rough_runs, fb_runs):
    hot, cool = rough_runs[("90", 0.3)], rough_runs[("30", 0.3)]
    assert np.nanmean(cool.h_central_m) > np.nanmean(hot.h_central_m)
    assert np.nanmin(cool.h_min_m) > 3 * np.nanmin(hot.h_min_m)
    # asperity interaction: the peak (asperity) pressure falls with the thicker film
    assert cool.p_max_pa.max() < 0.5 * hot.p_max_pa.max()
    # the longer window at 90 C has asperity contacts (measured: mean load fraction 0.36 %, peak
    # 3.2 %); at 30 C its film stays above the contact film (measured 0 %, h_min 0.36 um against 5 nm)
    hot_fb, cool_fb = fb_runs[0.0], window_run(LUB30, 0.3e-6, window=(0.30, 0.32), load_scale=FB_LOAD_SCALE)
    assert hot_fb.asperity_load_fraction.mean() > 1e-3
    assert cool_fb.asperity_load_fraction.mean() < 0.1 * hot_fb.asperity_load_fraction.mean()
    assert np.nanmin(cool_fb.h_min_m) > 10 * ehl.CONTACT_FILM_M


# The rough window's load over the example's at its position: asperity contacts in 10 of its 33
# steps at the default contact open width (at 1x, 2 of 40: the wider band keeps grid-scale
# near-contacts open)
FB_LOAD_SCALE = 1.5


def fb_window(scale=FB_LOAD_SCALE, **kw):
    """A longer rough window (Rq 0.3 um, 90 C) with asperity contacts."""
    return window_run(LUB90, 0.3e-6, window=(0.30, 0.32), load_scale=scale, snapshots=40, **kw)


@pytest.fixture(scope="module")
def fb_runs():
    return {d: fb_window(FB_LOAD_SCALE * (1.0 + d)) for d in (0.0, 1e-8, 1e-7)}


def test_rough_contacts_close_to_the_contact_film_and_never_interpenetrate(fb_runs):
    r = fb_runs[0.0]
    assert r.complementarity == "fischer_burmeister"           # the default for rough surfaces
    # asperity contacts happen in this window (up to 3.2 % of the load measured) ...
    assert r.asperity_load_fraction.max() > 0.02
    # ... and every node's gap stays at or above the contact film h_c: the contact rows hold
    # h = h_c (to the Newton tolerance, measured h_min 5.05 nm), no node is held at p = 0 with
    # closed surfaces. (The active set's reduced equation reached h = -0.19 um on this window.)
    assert np.nanmin(r.h_min_m) >= ehl.CONTACT_FILM_M * (1 - 1e-6)
    assert np.min(r.snapshot_h_m[np.isfinite(r.snapshot_h_m)]) >= ehl.CONTACT_FILM_M * (1 - 1e-6)
    assert np.all(r.snapshot_p_pa >= 0) and np.max(r.load_balance_error) < 1e-6


def test_rough_ehl_outputs_change_in_proportion_to_the_load(fb_runs):
    # The Eq. 12 loop needs a continuous EHL map. Measured here: a 1e-8 relative load change moves
    # Fs, cm, p_max by 1.3e-5, 7.6e-7, 8.4e-7 of their peaks (gains of 76-1308) and 1e-7 by exactly
    # 10x that. Asserted: gain below 1e4 and the ratio 10 within 20 % (a discrete switch of the
    # contact solution, as the active set had on the reduced grid, gave 4-56 % jumps for 1e-9).
    base, small_d, big_d = fb_runs[0.0], fb_runs[1e-8], fb_runs[1e-7]
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "p_max_pa"):
        peak = np.max(np.abs(getattr(base, name)))
        d1 = np.max(np.abs(getattr(small_d, name) - getattr(base, name))) / peak
        d2 = np.max(np.abs(getattr(big_d, name) - getattr(base, name))) / peak
        assert 0 < d1 < 1e4 * 1e-8, (name, d1)
        assert 8.0 < d2 / d1 < 12.0, (name, d1, d2)


def step20_state():
    """The solver and the state handed to step 20 of the rough window fb_window() (the previous
    solution under the moved roughness: asperities interpenetrate, gap-branch nodes take part)."""
    seen = {}

    class Spy(StepSolver):
        def solve(self, p, h0, st, where, *a, theta=None, travel_nodes=0.0, **k):
            if where.startswith("time step 20 ") and "n" not in seen:
                seen.update(solver=self, p=p.copy(), h0=h0, theta=theta.copy(), st=st, n=p.shape[0], travel=travel_nodes)
            return super().solve(p, h0, st, where, *a, theta=theta, travel_nodes=travel_nodes, **k)
    fb_window(step_solver=Spy)
    return seen


def test_fischer_burmeister_newton_step_and_jacobian():
    # a state from inside a rough engagement (step 20 of the window, with asperity contacts)
    seen = step20_state()
    S, st, n = seen["solver"], seen["st"], seen["n"]
    # the step's first Newton iterate: the previous solution under the moved roughness (asperities
    # interpenetrate, so gap-branch nodes take part), the fill fractions perturbed off 1
    rng = np.random.default_rng(1)
    p = seen["p"]
    th = np.minimum(seen["theta"], 1.0) - 0.05 * rng.random(n)
    th[0] = th[-1] = 1.0
    F, r0, da, db, gap = fbm.fb_system(S, p, seen["h0"], th, st)
    J = fb_jacobian_dense(S, p, F, da, db, gap, st)
    # the Jacobian against forward differences (step 1e-7 of each unknown's scale):
    # measured 4e-5 relative per row at worst (difference noise), asserted 1e-3
    scales = np.concatenate([np.full(n, S.p_scale), np.ones(n), [S.h_scale]])
    x0 = np.concatenate([p, th, [seen["h0"]]])
    cols = rng.choice(2 * n + 1, 40, replace=False)
    for j in cols:
        x = x0.copy()
        x[j] += 1e-7 * scales[j]
        fd = (fbm.fb_system(S, x[:n], x[-1], x[n:2 * n], st)[1] - r0) / 1e-7
        assert np.max(np.abs(fd - J[:, j])) <= 1e-3 * max(np.max(np.abs(fd)), 1e-12), j
    # the reduced step (phi rows of pressure-branch nodes eliminated) equals the full system's:
    # measured 4e-14, asserted 1e-9
    rs = 1.0 / np.abs(J).max(axis=1)
    d = np.linalg.solve(J * rs[:, None], -r0 * rs)
    dp, dth, dh0 = fbm.fb_step(S, p, F, r0, da, db, gap, st, False)
    assert gap[1:-1].any()                           # gap-branch nodes are part of the check
    # and so are the nodes cavitated at p = 0 that the dense step eliminates before its LU
    assert np.count_nonzero(~gap[1:-1] & (db[1:-1] <= EHLTuning().fb_eliminate_b1)) > n // 10
    assert np.max(np.abs(dp - d[:n] * S.p_scale)) <= 1e-9 * np.max(np.abs(dp))
    assert np.max(np.abs(dth - d[n:2 * n])) <= 1e-9 * np.max(np.abs(dth))
    assert abs(dh0 - d[-1] * S.h_scale) <= 1e-9 * abs(dh0)
    # and the Krylov solve of the same step agrees (GMRES to 1e-7 of the scaled residual; measured
    # 4e-5 relative in dp, asserted 1e-3)
    S.last_step = 1e-6
    dpk, dthk, dh0k = fbm.fb_step(S, p, F, r0, da, db, gap, st, True)
    assert np.max(np.abs(dpk - dp)) <= 1e-3 * np.max(np.abs(dp))


def test_fused_field_kernel_equals_the_numpy_reference():
    # the Newton iteration evaluates the Fischer-Burmeister system by one numba pass
    # (kernels.fb_fields); the numpy functions fields, residual, fischer_burmeister stay the
    # reference. States with asperity contacts (h <= h_c), cavitated and partly filled nodes and a
    # few slightly negative pressures (a Newton iterate can be): every field and row must agree to
    # round-off (measured 1e-15 relative; asserted 1e-12 of each quantity's scale)
    seen = step20_state()
    S, st, n = seen["solver"], seen["st"], seen["n"]
    rng = np.random.default_rng(7)
    p = seen["p"].copy()
    p[rng.choice(n, 5, replace=False)] = -1e-3 * S.p_scale
    th = np.minimum(seen["theta"], 1.0) - 0.05 * rng.random(n)
    # the second closes more gaps to the contact film; the third widens the faces' openness band
    # (ehl.contact_open_width), which both must take from the solver
    opens = []
    for h0, width in ((seen["h0"], S.open_width), (seen["h0"] - 2e-8, S.open_width), (seen["h0"], 2.5)):
        S = copy.copy(seen["solver"])
        S.open_width = width
        F, r, da, db, gap = fbm.fb_system(S, p, h0, th, st)
        Fr, rr, dar, dbr, gapr = fb_system_reference(S, p, h0, th, st)
        assert np.count_nonzero(Fr.contact) > 0 and np.count_nonzero(th < 1.0) > n // 10
        assert np.array_equal(gap, gapr) and np.array_equal(F.contact, Fr.contact)
        for name in ("h", "rho", "drho", "eta", "dlneta", "etas", "f", "fh", "fp", "m", "carry", "open", "dopen"):
            a, b = getattr(F, name), getattr(Fr, name)
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(b)), 1e-300), name
        for a, b, name in ((r[:n], rr[:n], "Reynolds"), (r[n:], rr[n:], "phi and load"), (da, dar, "da"), (db, dbr, "db")):
            assert np.max(np.abs(a - b)) <= 1e-12 * max(np.max(np.abs(b)), 1.0), name
        # and the Jacobian's bands (kernels.fb_bands against fields.bands with the end rows fixed, theta_bands)
        ends = np.zeros(n, dtype=bool)
        ends[0] = ends[-1] = True
        ref = (*fd.bands(p, Fr, st, S.grid.dx, ends), *fd.theta_bands(Fr, st, S.grid.dx))
        for a, b, name in zip(fbm.fb_bands(S, p, F, st), ref, ("ap", "ah", "tsub", "tdiag")):
            assert np.max(np.abs(a - b)) <= 1e-12 * np.max(np.abs(b)), name
        # the openness is 0 at h_c and 1 from (1 + width) h_c
        hc = ehl.CONTACT_FILM_M
        assert np.all(F.open[F.h >= (1 + width) * hc] == 1.0) and np.all(F.open[F.h <= hc] == 0.0)
        opens.append(F.open)
    # the wider band closes faces the default leaves open
    assert np.count_nonzero(opens[2] < opens[0]) > 0 and np.all(opens[2] <= opens[0])


def test_gap_predictor_closes_the_moved_roughness_and_keeps_the_solution():
    # the previous solution under the moved roughness of step 20 (the predictor's input)
    seen = step20_state()
    S, st, p, h0 = seen["solver"], seen["st"], seen["p"], seen["h0"]
    h_of = lambda q: h0 + S.grid.x**2 / (2 * st.req) + S.grid.deflect(q) - st.rough  # noqa: E731
    hc = ehl.CONTACT_FILM_M
    before = h_of(p)
    assert before.min() < 0.5 * hc                  # the moved asperities interpenetrate (measured -62 nm)
    q = fbm.close_gaps(S, p, h0, st)
    after = h_of(q)
    # every node at or above the contact film; pressure only added, and only where a gap closes
    assert after[1:-1].min() >= hc * (1 - 1e-9)
    assert np.all(q >= p)
    raised = q > p
    assert raised.any() and np.allclose(after[raised], hc, rtol=1e-9, atol=0)
    # only the first guess changes: Newton from either start ends on the same solution
    # (measured 2e-14 relative in p; asserted 1e-6, the Newton tolerance is 1e-7 p_H)
    sols = {}
    tuned = S.tuning
    for flag in (False, True):
        S.tuning = dataclasses.replace(tuned, fb_predict=flag)
        sols[flag] = fbm.solve_fb(S, p.copy(), h0, st, "check", None, False, seen["theta"].copy())
    (pa, h0a, Fa, ita, *_), (pb, h0b, Fb, itb, *_) = sols[False], sols[True]
    assert np.max(np.abs(pa - pb)) <= 1e-6 * pa.max() and abs(h0a - h0b) <= 1e-6 * abs(h0a)
    # the start carried with the surfaces' travel over the step (as solve_engagement passes it) ends
    # there too (measured: the same solution to 1.2e-14)
    assert seen["travel"] > 0.1
    pc, h0c, Fc, itc, *_ = fbm.solve_fb(S, p.copy(), h0, st, "check", None, False, seen["theta"].copy(), seen["travel"])
    assert np.max(np.abs(pc - pb)) <= 1e-6 * pb.max() and abs(h0c - h0b) <= 1e-6 * abs(h0b)


@pytest.mark.parametrize("half_width_m", [8e-6, 200e-6])
def test_gap_closing_is_the_elastic_contact_of_the_asperity(half_width_m):
    # kernels.close_gaps on a smooth parabolic asperity pressed 80 nm into a flat 50 nm film (no other
    # pressure): the contact pressure dp >= 0 on the closed patch A with K_AA dp_A = h_c - h_A. It sums
    # K dp over dp's columns for up to DIRECT_DEFLECTION_MAX_K contacts and uses the FFT above: the narrow
    # asperity closes a few nodes, the wide one tens. Checked against the dense solve of the same
    # problem (Toeplitz K) and the contact conditions; measured 2 and 50 nodes, 0 and 1.6e-14 of the peak
    # off the dense solve; asserted 1e-9.
    from tribodyn.core.ehl import kernels as kk
    grid = ehl.Grid(1e-4, 256, 2.27e11)
    hc = ehl.CONTACT_FILM_M
    u = grid.x / half_width_m
    rough = 80e-9 * np.maximum(1.0 - u * u, 0.0)
    zero = np.zeros(grid.n)
    q, _ = kk.close_gaps(zero, 50e-9, zero, rough, grid.kern, grid.kf, int(grid.nfft), hc, 10)
    h = 50e-9 + grid.deflect(q) - rough
    A = q > 0
    assert A.sum() >= 2 and (A.sum() > kk.DIRECT_DEFLECTION_MAX_K) == (half_width_m > 20e-6), A.sum()
    assert np.all(q >= 0) and h[1:-1].min() >= hc * (1 - 1e-9)
    assert np.allclose(h[A], hc, rtol=1e-9, atol=0)
    dense = np.linalg.solve(grid.dense[np.ix_(A, A)], hc - (50e-9 - rough[A]))
    assert np.max(np.abs(q[A] - dense)) <= 1e-9 * dense.max()


def test_transport_is_numpy_interp():
    # fields.transport (the predictor's carry of p and theta with the surfaces' travel) runs as a numba
    # kernel written as numpy.interp(i - nodes, i, a) term by term: the same numbers, at integer,
    # fractional, negative and beyond-the-grid shifts
    rng = np.random.default_rng(3)
    for n in (2, 7, 1024):
        a = rng.random(n)
        i = np.arange(n, dtype=float)
        for nodes in (0.25, 1.0, 1.75, 3.0 - 1e-12, -0.6, -2.0, n + 0.5):
            assert np.array_equal(fd.transport(a, nodes), np.interp(i - nodes, i, a)), (n, nodes)


def test_transported_and_closed_start_is_nearer_the_step_solution():
    # the predictor carries the previous pressure with the surfaces' travel over the step and closes
    # the gaps the moved asperities open; it is a better first guess than the previous state itself
    # (the iteration counts it saves are printed by `python -m bench ehl`)
    seen = step20_state()
    S, st, p, h0, theta = seen["solver"], seen["st"], seen["p"], seen["h0"], seen["theta"]
    sol = fbm.solve_fb(S, p.copy(), h0, st, "check", None, False, theta.copy(), seen["travel"])[0]
    moved = fd.transport(p, seen["travel"])
    moved[0] = moved[-1] = 0.0
    predicted = fbm.close_gaps(S, moved, h0, st)
    far = np.linalg.norm(p - sol)
    assert np.linalg.norm(moved - sol) < far
    assert np.linalg.norm(predicted - sol) < 0.9 * far, (np.linalg.norm(predicted - sol) / far)


def test_newton_kernel_is_the_python_iteration():
    # on small grids (dense deflection and LU) the whole Newton iteration of a step runs in one numba
    # kernel (kernels_dense.fb_newton_dense); fischer_burmeister.fb_newton's Python loop (used above
    # 256 nodes) is the reference: the same steps, line search and tests, so both converge every step
    # on the same roots. Measured on this window: cm, Fs, h_min equal to 1e-12 of their peaks;
    # asserted 1e-9. The iteration counts are not compared: an ulp of round-off in the deflection or
    # the LU can move a line search's accept and, at a kink of the semismooth system, the path
    ref = fb_window(tuning=EHLTuning(fb_newton_kernel=False))
    res = fb_window()
    assert res.grid_points <= DENSE_DEFLECTION_MAX_N
    for r in (ref, res):
        assert np.all(r.load_balance_error[r.in_contact] < 1e-6) and not any("fallback" in n for n in r.notes)
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m", "asperity_load_fraction"):
        a, b = getattr(res, name), getattr(ref, name)
        assert np.nanmax(np.abs(a - b)) <= 1e-9 * np.nanmax(np.abs(b)), name


def test_fill_bound_of_the_trial_iterates_keeps_the_roots():
    # tuning.fb_project_fill_bound holds a pressure-branch node's theta <= 1 in the line search's
    # trial iterates; a projection onto the bound, so the same discrete solution. Measured on this
    # window (kernel path): cm, Fs, h_min and the asperity load fraction equal to 6e-12 of their
    # peaks. Asserted: the roots to 1e-9, and no split steps either way
    runs = {flag: fb_window(tuning=EHLTuning(fb_project_fill_bound=flag)) for flag in (False, True)}
    a, b = runs[False], runs[True]
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m", "asperity_load_fraction"):
        x, y = getattr(a, name), getattr(b, name)
        assert np.nanmax(np.abs(x - y)) <= 1e-9 * np.nanmax(np.abs(x)), name
    assert not np.any(a.step_splits) and not np.any(b.step_splits)


def test_newton_kernel_that_does_not_converge_raises_where():
    # a step that does not converge in its iteration limit is an error naming the step, by either path
    seen = step20_state()
    S, st, p, h0 = seen["solver"], seen["st"], seen["p"], seen["h0"]
    for flag in (True, False):
        S.tuning = EHLTuning(fb_predict=False, fb_newton_kernel=flag)
        with pytest.raises(ConvergenceError, match="did not converge in 2 iterations") as e:
            fbm.solve_fb(S, p.copy(), h0, st, "time step 20 (check)", 2, False, seen["theta"].copy())
        assert "time step 20" in str(e.value)


def test_transport_carries_a_profile_downstream_and_keeps_its_mass():
    i = np.arange(64.0)
    a = np.exp(-((i - 20.0) / 3.0) ** 2)
    b = fd.transport(a, 1.5)
    centroid = lambda f: (i * f).sum() / f.sum()  # noqa: E731
    assert abs(b.sum() - a.sum()) <= 1e-12 * a.sum()
    assert abs(centroid(b) - centroid(a) - 1.5) <= 1e-9


def _reuse_case():
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.305), points=11)
    opts = lambda ls: EHLOptions(grid_points=320, max_dx_m=3e-6, linear_solver=ls)  # noqa: E731
    return kin, opts, Roughness.from_rq(0.3e-6)


def test_reused_factorisation_gives_the_dense_engagement_with_fewer_factorisations():
    kin, opts, rough = _reuse_case()
    dense = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("dense"))
    reuse = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"))
    auto = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("auto"))
    # same equations, the linear solves inexact (GMRES to 1e-2 x the last Newton step, down to 1e-7):
    # Newton's last steps are converged ones (quadratic), so the steps end on the same roots
    # (measured: Fs 1.5e-12, cm 1e-13, h_min 5e-13 of their peaks); 1e-9 leaves room for round-off
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m"):
        a, b = getattr(reuse, name), getattr(dense, name)
        assert np.max(np.abs(a - b)) <= 1e-9 * np.max(np.abs(b)), name
    # Newton steps reuse earlier factorisations. Both counts hinge on round-off (the semismooth path):
    # measured 65 against 152, 92 against 185 with the viscosity 2 ulp larger, 116 against 150 with
    # vmath's exp and log (within 1-2 ulp of numpy's); asserted: 15 % fewer
    assert reuse.factorizations < 0.85 * dense.factorizations
    # "auto" above tuning.krylov_min_n nodes on a rough contact is "distributive", on the same roots
    assert auto.grid_points > EHLTuning().krylov_min_n
    distributive = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("distributive"))
    np.testing.assert_array_equal(auto.sliding_friction_n, distributive.sliding_friction_n)
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m"):
        a, b = getattr(auto, name), getattr(dense, name)
        assert np.max(np.abs(a - b)) <= 1e-6 * np.max(np.abs(b)), name


def test_a_reused_factorisation_that_fails_is_replaced_by_a_fresh_one():
    kin, opts, rough = _reuse_case()
    dense = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("dense"))
    # GMRES that never converges on a reused factorisation: every Newton step factorises afresh,
    # and the engagement is the dense one exactly (the fresh factorisation's solve is direct)
    never = EHLTuning(reuse_gmres_max=1, fb_krylov_rtol_max=1e-300, krylov_rtol=1e-300)
    failing = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"), tuning=never)
    assert failing.factorizations == dense.factorizations
    np.testing.assert_allclose(failing.sliding_friction_n, dense.sliding_friction_n, rtol=1e-12, atol=0)
    np.testing.assert_allclose(failing.mesh_damping_ns_per_m, dense.mesh_damping_ns_per_m, rtol=1e-12, atol=0)


def observing_reuse(seen, fail_fresh_single=False):
    """A StepSolver whose "reuse" direct solver records the first factorisation with many eliminated
    nodes (and the operator of its system), or fails the GMRES of each fresh single-precision one."""
    class Observed(StepSolver):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            direct = self.direct
            fb, gm = direct.fischer_burmeister, direct._gmres

            def fischer_burmeister(sy):
                out = fb(sy)
                f = direct.fb_kept
                if "f" not in seen and f is not None and f.S.size > 20:
                    seen["f"], seen["op"] = f, fb_operator(self, sy)
                return out

            def gmres(f, sy):
                if fail_fresh_single and f.lu[0].dtype == np.float32 and direct.fb_kept is f and f is not seen.get("fresh"):
                    seen["fresh"] = f                 # the fresh factorisation's own step
                    seen.setdefault("solvers", []).append(self)
                    return None, 0, False
                return gm(f, sy)
            direct.fischer_burmeister, direct._gmres = fischer_burmeister, gmres
    return Observed


@pytest.mark.parametrize("single", [False, True])
def test_factorisation_solve_inverts_the_newton_matrix(single):
    # FBFactor.solve (the eliminated cavitated runs, then the LU) applied to J x gives x back, for
    # the system of a rough step with many eliminated nodes
    kin, opts, rough = _reuse_case()
    seen = {}
    res = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"), tuning=EHLTuning(fb_single_lu=single),
                               step_solver=observing_reuse(seen))
    f, op = seen["f"], seen["op"]
    assert (f.lu[0].dtype == np.float32) == single
    x = np.random.default_rng(1).standard_normal(f.n + f.G.size + 1)
    y = f.solve(op(x) * f.rs)
    # double: exact to round-off; single (a preconditioner of GMRES on the exact system): measured
    # 3.3e-5 of max|x|, asserted 1e-3 (GMRES then needs a few iterations where the double LU needs none)
    assert np.max(np.abs(y - x)) <= (1e-3 if single else 1e-8) * np.max(np.abs(x))
    if single:
        # the Newton steps are those of the exact system: the same engagement as with double LUs
        # (measured 1e-11 of the peaks; asserted 1e-8, the GMRES tolerance goes down to 1e-7 of a step)
        ref = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"), tuning=EHLTuning(fb_single_lu=False))
        for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m"):
            a, b = getattr(res, name), getattr(ref, name)
            assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b)), name


def test_a_single_precision_step_that_fails_is_factorised_again_in_double():
    # GMRES on a fresh single-precision factorisation not converging (forced here; 0 times measured)
    # falls back to the double LU of the same (intact) matrix: the same engagement as double LUs
    kin, opts, rough = _reuse_case()
    ref = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"), tuning=EHLTuning(fb_single_lu=False))
    seen = {"f": None}
    res = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts("reuse"), step_solver=observing_reuse(seen, True))
    solvers = seen.get("solvers", [])
    assert solvers and solvers[-1].n_single_fail > 0
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "h_min_m"):
        a, b = getattr(res, name), getattr(ref, name)
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(b)), name


def test_contact_nodes_carry_the_load_in_the_dry_limit():
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    slow = dataclasses.replace(kin, u1_m_s=kin.u1_m_s * 1e-3, u2_m_s=kin.u2_m_s * 1e-3,
                               u1_kinematic_m_s=kin.u1_kinematic_m_s * 1e-3, u2_kinematic_m_s=kin.u2_kinematic_m_s * 1e-3)
    res = ehl.solve_engagement(slow, LUB90, Roughness(), GEAR, EHLOptions(grid_points=256, steps_per_engagement=4))
    # ur ~ 1 cm/s, steady start: the gap closes to the contact film over much of the contact and
    # boundary friction mu_b p there dominates Fs (the transient steps that follow keep a squeeze
    # film, the load fraction drops: the film cannot drain in 10 us)
    ale = res.asperity_load_fraction[0]
    assert ale > 0.3
    w = float(np.interp(res.time_s[0], slow.time_s, slow.load_n))
    assert abs(abs(res.sliding_friction_n[0]) / (LUB90.boundary_friction * w * ale) - 1) < 0.1
    assert np.all(res.asperity_load_fraction[1:] < ale)


# ---------------------------------------------------------------------------------------------
# roughness profiles

def test_synthetic_profile_rms_seed_and_correlation():
    a = rgh.synthetic_profile(0.66e-6, 10e-6, 4e-3, 0.5e-6, seed=7)
    b = rgh.synthetic_profile(0.66e-6, 10e-6, 4e-3, 0.5e-6, seed=7)
    c = rgh.synthetic_profile(0.66e-6, 10e-6, 4e-3, 0.5e-6, seed=8)
    assert abs(a.rq_m / 0.66e-6 - 1) < 1e-12
    assert np.array_equal(a.z_m, b.z_m) and not np.allclose(a.z_m, c.z_m)
    z = a.z_m - a.z_m.mean()
    lag = int(round(10e-6 / 0.5e-6))
    acf = np.mean(z[:-lag] * z[lag:]) / np.mean(z * z)
    # exponential ACF exp(-1) at one correlation length; the 8 um low-pass and the finite trace
    # (400 correlation lengths) move it by about 0.1
    assert abs(acf - math.exp(-1)) < 0.12


def film_roughness(res, kin):
    """S1 + S2 - h0 at each snapshot, recovered from the film (Eq. 6): x^2/2R + v(p) - h."""
    req = hertz.equivalent_radius(kin.r1_m, kin.r2_m)
    grid = ehl.Grid(float(hertz.half_width(kin.load_n / kin.face_width_m, req, EP).max()), res.grid_points, EP)
    assert np.array_equal(grid.x, res.x_m)
    r = np.interp(res.time_s[res.snapshot_steps], kin.time_s, req)
    return np.array([grid.x**2 / (2 * rk) + grid.deflect(p) - h
                     for rk, p, h in zip(r, res.snapshot_p_pa, res.snapshot_h_m)])


def uniform_speed_run(f1, f2, rq_m, steps=5):
    """A rough window whose pinion (gear) surface moves f1 (f2) grid cells a time step, every step."""
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.305), points=11)
    amax = float(hertz.half_width(kin.load_n / kin.face_width_m, hertz.equivalent_radius(kin.r1_m, kin.r2_m), EP).max())
    u = ehl.Grid(amax, 128, EP).dx * steps / (kin.time_s[-1] - kin.time_s[0])
    one = np.full_like(kin.u1_m_s, u)
    kin = dataclasses.replace(kin, u1_m_s=f1 * one, u2_m_s=f2 * one, u1_kinematic_m_s=f1 * one, u2_kinematic_m_s=f2 * one)
    res = ehl.solve_engagement(kin, LUB90, Roughness.from_rq(rq_m), GEAR,
                               EHLOptions(grid_points=128, max_dx_m=8e-6, steps_per_engagement=steps), snapshots=steps + 1)
    assert res.grid_points == 128 and res.snapshot_steps.tolist() == list(range(steps + 1))
    return film_roughness(res, kin)


def test_profile_moves_with_its_surface():
    # S_j(x, t) = z_j(x - X_j(t)): after a travel of m cells the roughness the film sees is the
    # stationary one shifted by m cells (h0 moves the whole film, hence the std of the difference).
    # Measured 3e-14 Rq; asserted 1e-3 Rq. Unshifted the steps differ by 0.9-1.9 Rq.
    rq = 0.3e-6
    s = uniform_speed_run(1.0, 1.0, rq)
    for m in range(1, s.shape[0]):
        assert np.std(s[m][m:] - s[0][:-m]) < 1e-3 * rq, m
        assert np.std(s[m] - s[0]) > 0.5 * rq, m
    # each surface with its own speed: the pinion 2 cells a step, the gear 1. Shifting a step by one
    # cell cancels the gear's profile; what is left, the pinion's, travels 2 cells a step
    s = uniform_speed_run(2.0, 1.0, rq)
    a = s[1:, 1:] - s[:-1, :-1]
    for k in range(a.shape[0] - 1):
        assert np.std(a[k + 1][2:] - a[k][:-2]) < 1e-3 * rq, k
        assert np.std(a[k]) > 0.3 * rq and np.std(a[k + 1][1:] - a[k][:-1]) > 0.3 * rq, k


def test_composite_roughness_is_the_two_profiles_sum():
    # the engagement samples S1 + S2 by one kernel (roughness.composite_at): the same numbers as the
    # two profiles' own interpolation at xi = x - travel + offset, beyond the traces too (periodic)
    p1, p2 = rgh.surface_profiles(Roughness.from_rq(0.66e-6), 2e-4, 0.73e-6)
    x = np.linspace(0.0, 3e-4, 1024)
    for t1, t2, o1, o2 in [(0.0, 0.0, 1e-5, 2e-5), (1.3e-6, 2.7e-6, 4e-5, 5e-5), (3.1e-4, 1.7e-4, 2e-5, 1e-5)]:
        got = rgh.composite_at(p1.z_m, p1.xi0_m, p1.spacing_m, t1, o1, p2.z_m, p2.xi0_m, p2.spacing_m, t2, o2, x)
        assert np.array_equal(got, p1.at(x - t1 + o1) + p2.at(x - t2 + o2))


def test_csv_trace_resampled(tmp_path):
    x = np.linspace(0, 2e-3, 801)
    z = 0.4e-6 * np.sin(2 * np.pi * x / 50e-6) + 1e-6
    path = tmp_path / "trace.csv"
    np.savetxt(path, np.column_stack([x, z]), delimiter=",", header="position_m,height_m", comments="")
    prof = rgh.trace_profile(path, 1e-3, 1e-6)
    assert abs(prof.z_m.mean()) < 1e-9        # mean removed
    assert abs(prof.rq_m - 0.4e-6 / math.sqrt(2)) < 0.01e-6
    # inside the trace the resampled profile is the sine itself (linear interpolation of a 50 um
    # wave on 2.5 um samples: error about (pi dx / lambda)^2 / 2 of the amplitude; measured 1.2 %)
    xi = np.linspace(10e-6, 1.9e-3, 777)
    assert np.max(np.abs(prof.at(xi) - 0.4e-6 * np.sin(2 * np.pi * xi / 50e-6))) < 0.02 * 0.4e-6
    rough = Roughness(kind="file", file_pinion=str(path), file_gear=str(path))
    p1, p2 = rgh.surface_profiles(rough, 5e-3, 1e-6)
    # a 2 mm trace asked to cover 5 mm: a mirrored copy is appended (the wrap stays continuous) and
    # beyond it the profile repeats; both teeth read the same file, so the same profile
    n = p1.z_m.shape[0] // 2
    assert p1.z_m.shape[0] == 2 * n and n * 1e-6 >= 1.99e-3
    assert np.array_equal(p1.z_m[n:], p1.z_m[:n][::-1]) and np.array_equal(p1.z_m, p2.z_m)
    period = 2 * n * 1e-6
    assert np.allclose(p1.at(xi + 2 * period), p1.at(xi), rtol=0, atol=1e-12 * 0.4e-6)
    assert abs(p1.at(period - 0.5e-6) - p1.at(period + 0.5e-6)) < 2 * np.pi * 0.4e-6 / 50e-6 * 1e-6


# ---------------------------------------------------------------------------------------------
# CLI (DESIGN §4)

def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "tribodyn", "ehl", *args], capture_output=True, text=True, timeout=120)


def test_cli_ehl_json():
    out = run_cli("--load", "2.4e5", "--radius", "0.0128", "--rolling-speed", "10", "--slide-roll", "0.3",
                  "--temperature", "90", "--grid-points", "256", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    for key in ("h_central_m", "h_min_m", "p_max_pa", "friction_coefficient", "hertz_half_width_m", "eta0_pa_s",
                "alpha_per_pa", "eyring_stress_pa", "grid_points", "dx_m"):
        assert key in d
    assert d["grid_points"] == 256 and 0 < d["h_min_m"] < d["h_central_m"]
    assert d["eta0_pa_s"] == pytest.approx(LUB90.eta0_pa_s)


@pytest.mark.parametrize("args,option", [(("--load", "-5"), "--load"), (("--radius", "0"), "--radius"),
                                         (("--temperature", "400"), "--temperature"),
                                         (("--slide-roll", "3"), "--slide-roll")])
def test_cli_ehl_bad_value_one_line_exit_2(args, option):
    out = run_cli(*args, "--json")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and option in lines[0] and out.stdout == ""


# ---------------------------------------------------------------------------------------------
# linear solvers: the Krylov Newton step (banded-preconditioned GMRES, O(N log N) an iteration)
# solves the same discrete equations as the dense LU

@pytest.mark.parametrize("rq_m, window", [(0.0, (0.30, 0.36)), (0.3e-6, (0.30, 0.3015))])
def test_krylov_and_dense_newton_give_the_same_engagement(rq_m, window):
    kin = ehl.example_kinematics(3000.0, window=window, points=11)
    opts = dict(grid_points=384, max_dx_m=1e-6)
    runs = {ls: ehl.solve_engagement(kin, LUB90, Roughness.from_rq(rq_m) if rq_m else Roughness(), GEAR,
                                     EHLOptions(linear_solver=ls, **opts), snapshots=50) for ls in ("dense", "krylov")}
    d, k = runs["dense"], runs["krylov"]
    assert d.grid_points == k.grid_points >= 384 and np.array_equal(d.time_s, k.time_s)
    assert np.max(k.load_balance_error) < 1e-6
    # physical: no unloaded node where the surfaces interpenetrate (h < 0 with p = 0)
    assert not np.any((k.snapshot_p_pa <= 0) & (k.snapshot_h_m < 0)), "Krylov: unloaded interpenetration"
    # Smooth (active set): both stop at max |dp| < 1e-7 p_H with the cavitated set complementary to
    # TOL_CAV = 1e-4 p_H: measured 3e-5 relative, asserted 2e-3 at every step.
    # Rough (Fischer-Burmeister, one semismooth system with a unique solution here): measured 1e-12
    # relative at every step (N = 517), asserted 1e-6 (the Newton tolerance is 1e-7 p_H). With the
    # active set the two paths ended with different contact nodes (Fs up to 35 % apart at one step).
    assert k.complementarity == ("active_set" if rq_m == 0 else "fischer_burmeister")
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "rolling_friction_n", "p_max_pa", "h_min_m"):
        a, b = getattr(k, name), getattr(d, name)
        assert np.max(np.abs(a - b)) <= (2e-3 if rq_m == 0 else 1e-6) * np.max(np.abs(b)), name


def test_active_set_krylov_kernel_solves_the_bordered_newton_system():
    # the smooth path's Newton step (linear_krylov.active_set_krylov: band LU and GMRES in one numba
    # call) on a Newton state of a smooth engagement: J d = res for the dense bordered Jacobian
    # (kernels_dense.bordered_jacobian), to the GMRES tolerance asked (1e-10)
    from tribodyn.core.ehl import kernels_dense as kd
    from tribodyn.core.ehl import linear_krylov as lk
    seen = {}
    original = lk.BandedKrylov.active_set

    def spy(self, p, F, st, fixed, res):
        if "p" not in seen and st.inv_dt:
            seen.update(S=self.S, p=p.copy(), F=F, st=st, fixed=fixed.copy(), res=res.copy())
        return original(self, p, F, st, fixed, res)
    lk.BandedKrylov.active_set = spy
    try:
        kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
        ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, EHLOptions(grid_points=384, max_dx_m=1e-6,
                                                                       linear_solver="krylov"))
    finally:
        lk.BandedKrylov.active_set = original
    S, st = seen["S"], seen["st"]
    grid, n = S.grid, S.grid.n
    ap, ah = fd.bands(seen["p"], seen["F"], st, grid.dx, seen["fixed"])
    J = np.empty((n + 1, n + 1))
    rsd = kd.bordered_jacobian(ap, ah, grid.kern, grid.dx / st.w, S.p_scale, S.h_scale, J)
    J /= rsd[:, None]
    t = S.tuning
    V, Z, H = np.empty((t.krylov_max + 1, n + 1)), np.empty((t.krylov_max, n + 1)), np.zeros((t.krylov_max + 1, t.krylov_max))
    res = seen["res"]
    d, rs, its, status = lk.active_set_krylov(ap, ah, grid.kern, grid.kf, grid.nfft,
                                              t.krylov_band, S.p_scale, S.h_scale, st.w / (grid.dx * S.p_scale),
                                              grid.dx / st.w, res, 1e-10, t.krylov_max, t.krylov_restarts, V, Z, H)
    assert status == 0 and its > 1
    assert np.linalg.norm(rs * (J @ d - res)) <= 1.01e-10 * np.linalg.norm(rs * res)
    ref = np.linalg.solve(J, res)
    # measured: residual 2.2e-11, step 1.9e-10 relative off the dense solve (18 GMRES products)
    assert np.max(np.abs(d - ref)) <= 1e-8 * np.max(np.abs(ref))


@pytest.mark.parametrize("rq_m", [0.0, 0.66e-6])
def test_friction_kernel_is_the_numpy_sums(rq_m, monkeypatch):
    # results.step_outputs sums cm, Fs, Fr, F1, F2, the friction power and the step's summary (asperity
    # load fraction, h_min, p_max) in one numba pass; the numpy forms (tests/ehl_reference, and the
    # summary's below) are the reference: the smooth (active set: w 0 or 1) and the rough
    # (Fischer-Burmeister: smoothstep weights, asperity contacts) states of a window, both film-shear
    # forms. Measured: 2e-15 relative; asserted 1e-12 (summation order only)
    from tribodyn.core.ehl import engagement as eng
    from tribodyn.core.ehl import results as res
    seen = []

    def spy(*a):
        seen.append(a)
        return res.step_outputs(*a)
    monkeypatch.setattr(eng, "step_outputs", spy)
    kin = ehl.example_kinematics(3000.0, window=(0.86, 0.875), points=11)
    result = ehl.solve_engagement(kin, LUB90, Roughness.from_rq(rq_m) if rq_m else Roughness(), GEAR,
                                  EHLOptions(grid_points=256, max_dx_m=3e-6))
    assert len(seen) >= 5
    for a in seen:
        p, F = a[0], a[1]
        w = res.film_weight(F)
        for form in ("paper", "eyring"):
            got = res.step_outputs(*a[:8], form)
            assert got[:6] == res.friction_forces(*a[:8], form) == res.friction_forces(*a[:8], form, w)
            ref = friction_forces_reference(*a[:8], form)
            for g, r, name in zip(got, ref, ("cm", "fs", "fr", "f1", "f2", "power")):
                assert abs(g - r) <= 1e-12 * max(abs(r), 1e-300), (name, form, g, r)
        # the asperity share of the load: the contact nodes (active set) or the closed part 1 - w
        closed = F.contact if F.open is None else 1.0 - w
        assert got[6] == pytest.approx(np.sum(closed * p) / p.sum(), rel=1e-12, abs=1e-300)
        assert got[7] == F.h[p > 0].min() and got[8] == p.max()
    # the engagement's arrays hold them
    on = np.nonzero(result.in_contact)[0]
    assert np.array_equal(result.p_max_pa[on[-1]], seen[-1][0].max())
    if rq_m:
        F = seen[-1][1]
        assert np.any((F.h > ehl.CONTACT_FILM_M * 1.001) & (F.h < ehl.CONTACT_FILM_M * 1.1)), "no blended node"


def test_warm_start_from_the_previous_feedback_gives_the_same_engagement_in_fewer_iterations():
    # the Eq. 12 loop hands each engagement the last one's per-step solutions (core.coupling.ehl_step)
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    opts = EHLOptions(grid_points=256, max_dx_m=3e-6)
    rough = Roughness.from_rq(0.3e-6)
    first = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts, keep_states=True)
    assert first.states is not None and first.states.solved[1:].all()
    nxt = dataclasses.replace(kin, load_n=kin.load_n * (1.0 + 1e-4))     # the next feedback's loads
    cold = ehl.solve_engagement(nxt, LUB90, rough, GEAR, opts)
    warm = ehl.solve_engagement(nxt, LUB90, rough, GEAR, opts, warm_start=first.states)
    steps = cold.time_s.shape[0]
    assert cold.warm_steps == 0 and warm.warm_steps >= 0.9 * (steps - 1)
    # the same equations, so the same solution to the Newton tolerance (1e-7 p_H): measured 5e-12
    # of the Fs peak (cm 3e-13), asserted 1e-5
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m"):
        a, b = getattr(cold, name), getattr(warm, name)
        assert np.max(np.abs(a - b)) <= 1e-5 * np.max(np.abs(a)), name
    # and far fewer Newton iterations (measured: 5.8 instead of 12.2 a step, 20 of 21 steps warm)
    assert warm.newton_iterations[1:].mean() < 0.6 * cold.newton_iterations[1:].mean()
    # states of another grid are ignored, not misused
    other = ehl.solve_engagement(nxt, LUB90, rough, GEAR, EHLOptions(grid_points=300, max_dx_m=3e-6),
                                 warm_start=first.states)
    assert other.warm_steps == 0
    # nor are the states of loads that moved more than tuning.warm_load_change (the first feedbacks: ~1 %)
    far = dataclasses.replace(kin, load_n=kin.load_n * (1.0 + 2.0 * EHLTuning().warm_load_change))
    moved = ehl.solve_engagement(far, LUB90, rough, GEAR, opts, warm_start=first.states)
    assert moved.warm_steps == 0 and not any("warm-start" in n for n in moved.notes)


def test_warm_start_budget_follows_the_cold_steps_between_its_floor_and_cap():
    # a warm try may take as many Newton iterations as this engagement's cold steps took on average
    # (a reduced grid's 20-33), never fewer than tuning.warm_max_newton nor more than its cap
    tu = EHLTuning()
    grid = ehl.Grid(1.85e-4, 64, EP)
    S = StepSolver(grid, fd.Lub.of(LUB90), 1e9, 1e-5, "dense", "fischer_burmeister")
    assert fbm.warm_budget(S) == tu.warm_max_newton                      # no cold step yet
    S.cold_iterations, S.cold_steps = 5 * 8, 8
    assert fbm.warm_budget(S) == tu.warm_max_newton
    S.cold_iterations, S.cold_steps = 25 * 8 + 2, 8
    assert fbm.warm_budget(S) == 25
    S.cold_iterations, S.cold_steps = 90 * 8, 8
    assert fbm.warm_budget(S) == tu.warm_max_newton_cap
    # solve_engagement counts its cold steps: every step of an engagement without a warm start
    seen = []

    class Seen(StepSolver):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            seen.append(self)
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.303), points=11)
    r = ehl.solve_engagement(kin, LUB90, Roughness.from_rq(0.3e-6), GEAR, EHLOptions(grid_points=128, max_dx_m=8e-6),
                             step_solver=Seen)
    S = seen[-1]
    assert S.cold_steps >= r.time_s.shape[0] - 1
    # every step's Newton iterations are counted (the start and the roughness ramp count too)
    assert S.cold_iterations >= r.newton_iterations[1:].sum() > 0
    assert fbm.warm_budget(S) == min(tu.warm_max_newton_cap, max(tu.warm_max_newton, round(S.cold_iterations / S.cold_steps)))


def test_rough_cells_per_step_scales_the_rule_time_step():
    # dt = c dx / max|u| (ehl.rough_cells_per_step): c = 2 halves the rule's step count, the roughness
    # moves 2 cells a step, and a kept discretisation keeps it; out of range is refused by name
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    rough = Roughness.from_rq(0.3e-6)
    one = ehl.solve_engagement(kin, LUB90, rough, GEAR, EHLOptions(grid_points=128, max_dx_m=8e-6, rough_cells_per_step=1.0))
    two = ehl.solve_engagement(kin, LUB90, rough, GEAR, EHLOptions(grid_points=128, max_dx_m=8e-6, rough_cells_per_step=2.0))
    umax = max(np.abs(kin.u1_m_s).max(), np.abs(kin.u2_m_s).max())
    assert umax * one.dt_s / one.dx_m == pytest.approx(1.0, abs=0.05)
    assert umax * two.dt_s / two.dx_m == pytest.approx(2.0, abs=0.1)
    assert abs(2 * (two.time_s.shape[0] - 1) - (one.time_s.shape[0] - 1)) <= 2
    assert np.max(np.abs(two.load_balance_error[two.in_contact])) < 1e-6
    nxt = dataclasses.replace(kin, load_n=kin.load_n * 1.03)
    kept = ehl.solve_engagement(nxt, LUB90, rough, GEAR, EHLOptions(grid_points=128, max_dx_m=8e-6, rough_cells_per_step=2.0),
                                discretization=two.discretization)
    assert np.array_equal(kept.time_s, two.time_s) and any("kept" in n for n in kept.notes)
    with pytest.raises(InputError, match="ehl.rough_cells_per_step"):
        EHLOptions(rough_cells_per_step=16.0)
    with pytest.raises(InputError, match=r"ehl.contact_open_width.*0.1.*10"):
        EHLOptions(contact_open_width=0.0)


def test_a_rough_engagement_on_a_grid_coarser_than_the_converged_dx_says_so():
    # rough Fs is not grid-converged above ROUGH_CONVERGED_DX_M (bench refine_dt_rough): the result says
    # so, naming its dx; at that dx it does not, and a smooth engagement never does
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.3004), points=5)
    rough = Roughness.from_rq(0.66e-6)
    coarse = ehl.solve_engagement(kin, LUB90, rough, GEAR, EHLOptions(grid_points=128, max_dx_m=8e-6))
    said = [n for n in coarse.notes if "not grid-converged" in n]
    assert len(said) == 1 and f"dx = {coarse.dx_m * 1e6:.3g} um" in said[0], coarse.notes
    assert coarse.grid_converged is False
    fine = ehl.solve_engagement(kin, LUB90, rough, GEAR, EHLOptions(grid_points=64, max_dx_m=ehl.ROUGH_CONVERGED_DX_M))
    assert fine.dx_m <= ehl.ROUGH_CONVERGED_DX_M and not any("grid-converged" in n for n in fine.notes), fine.notes
    assert fine.grid_converged is True
    smooth = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=2))
    assert not any("grid-converged" in n for n in smooth.notes) and smooth.grid_converged


def test_the_next_feedback_keeps_the_grid_and_time_steps_while_they_fit():
    # chosen afresh, the rule's step count ceil(T max|u| / dx) and the domain (amax of the peak load)
    # moved with every feedback's dynamics (1137 <-> 1138 steps at 2900 Hz Rq 0.66 um), so the loop's
    # EHL map jumped by the discretisation error and no warm start matched
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    opts = EHLOptions(grid_points=256, max_dx_m=3e-6)
    rough = Roughness.from_rq(0.3e-6)
    first = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts, keep_states=True)
    d = first.discretization
    assert d.steps == first.time_s.shape[0] - 1 and d.grid_points == first.grid_points and d.rough
    # 3 % more load (amax +1.5 %) and 8 % faster surfaces: fresh, both would change ...
    nxt = dataclasses.replace(kin, load_n=kin.load_n * 1.03, u1_m_s=kin.u1_m_s * 1.08, u2_m_s=kin.u2_m_s * 1.08)
    fresh = ehl.solve_engagement(nxt, LUB90, rough, GEAR, opts)
    assert fresh.time_s.shape[0] != first.time_s.shape[0] and fresh.dx_m != first.dx_m
    # ... handed the discretisation, the engagement keeps it (and so a warm start's states fit)
    kept = ehl.solve_engagement(nxt, LUB90, rough, GEAR, opts, discretization=d)
    assert np.array_equal(kept.time_s, first.time_s) and np.array_equal(kept.x_m, first.x_m)
    assert kept.discretization == d and any("kept" in n for n in kept.notes)
    assert np.max(np.abs(kept.load_balance_error[kept.in_contact])) < 1e-6
    # beyond DISCRETIZATION_MARGIN (here amax + 14 %) it is chosen afresh, and said so
    far = dataclasses.replace(kin, load_n=kin.load_n * 1.3)
    other = ehl.solve_engagement(far, LUB90, rough, GEAR, opts, discretization=d)
    assert other.dx_m != first.dx_m and any("chosen afresh" in n and "amax" in n for n in other.notes)
    # smooth engagements choose afresh (their step count depends only on the time span, dx moves
    # continuously with amax): a smooth engagement is a function of its inputs alone
    sm = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=4))
    nxt_sm = dataclasses.replace(kin, load_n=kin.load_n * 1.03)
    sm2 = ehl.solve_engagement(nxt_sm, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=4),
                               discretization=sm.discretization)
    sm3 = ehl.solve_engagement(nxt_sm, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=4))
    assert np.array_equal(sm2.x_m, sm3.x_m) and not np.array_equal(sm2.x_m, sm.x_m)
    assert np.array_equal(sm2.sliding_friction_n, sm3.sliding_friction_n) and not sm2.notes
    # a rough discretisation does not serve a smooth engagement, nor other options
    assert ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, small_opts(steps_per_engagement=4),
                                discretization=d).discretization != d
    other_opts = ehl.solve_engagement(nxt, LUB90, rough, GEAR, EHLOptions(grid_points=256, max_dx_m=2.5e-6),
                                      discretization=d)
    assert any("chosen afresh: other roughness or EHL options" in n for n in other_opts.notes)


def test_an_engagement_is_causal_in_the_surface_speeds():
    # the roughness is anchored at the start of contact by the nominal travel: changing the surface
    # speeds late in the engagement leaves its earlier steps exactly as they were (anchored at the end,
    # as before, the whole pattern moved with the total travel and every step changed)
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    opts = EHLOptions(grid_points=256, max_dx_m=3e-6)
    rough = Roughness.from_rq(0.3e-6)
    a = ehl.solve_engagement(kin, LUB90, rough, GEAR, opts)
    late = np.where(kin.engagement_position > 0.308, 1.001, 1.0)
    b = ehl.solve_engagement(dataclasses.replace(kin, u1_m_s=kin.u1_m_s * late), LUB90, rough, GEAR, opts,
                             discretization=a.discretization)
    early = b.engagement_position < 0.307     # the speeds are interpolated between kinematics points
    later = b.engagement_position > 0.3088
    assert early.sum() > 5 and later.sum() >= 2       # the default rough step (2 cells): 11 steps here
    assert np.array_equal(a.sliding_friction_n[early], b.sliding_friction_n[early])
    assert not np.array_equal(a.sliding_friction_n[later], b.sliding_friction_n[later])
