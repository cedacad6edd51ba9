"""Involute geometry (DESIGN §1 derived values), mesh excitation and the load-sharing model."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from tribodyn.core.config import Config, GearPair, MeshExcitation, OperatingPoint
from tribodyn.core.excitation import (compare_with_table2, load_sharing, mesh_excitation, mesh_stiffness,
                                      quasi_static_tooth_loads, single_pair_stiffness, static_transmission_error,
                                      tip_relief_gap)
from tribodyn.core.geometry import mesh_geometry


@pytest.fixture(scope="module")
def geom():
    return mesh_geometry(GearPair())


def test_derived_values_match_design(geom):
    # DESIGN §1 prints these to 4-5 significant figures; tolerances are half a unit of the last digit
    assert geom.contact_ratio == pytest.approx(1.7547, abs=5e-5)
    assert geom.roll_angle_pitch_deg == pytest.approx(20.85, abs=5e-3)
    assert geom.base_pitch_m * 1e3 == pytest.approx(8.856, abs=5e-4)
    assert geom.path_of_contact_m * 1e3 == pytest.approx(15.54, abs=5e-3)
    assert geom.rb1_m * 1e3 == pytest.approx(70.477, abs=5e-4)
    assert 2 * geom.rb1_m * 1e3 == pytest.approx(140.95, abs=5e-3)   # Table 1 base diameter
    assert geom.n_pairs == 2


def test_positions_radii_and_kinematics(geom):
    s = np.linspace(0.0, geom.contact_ratio, 101)
    np.testing.assert_allclose(geom.r1_at(s) + geom.r2_at(s), geom.line_of_action_m, rtol=1e-14)
    # the contact point at the SAP lies on the gear tip circle, at s = contact ratio on the pinion tip
    assert geom.radius_at(0.0, gear=2) == pytest.approx(geom.ra2_m, rel=1e-12)
    assert geom.radius_at(geom.contact_ratio, gear=1) == pytest.approx(geom.ra1_m, rel=1e-12)
    assert geom.radius_at(geom.pitch_position, gear=1) == pytest.approx(geom.r1_pitch_radius_m, rel=1e-12)
    # unity ratio: pure rolling at the pitch point, sliding changes sign there
    u1, u2, ur, us = geom.kinematic_velocities(np.array([0.0, geom.pitch_position, geom.contact_ratio]), 3000.0)
    assert abs(us[1]) < 1e-12 * ur[1] and us[0] < 0 < us[2]
    w1 = 2 * math.pi * 3000.0 / 50
    assert ur[1] == pytest.approx(w1 * geom.r1_pitch_m, rel=1e-12)
    # two pairs in contact for (contact ratio - 1) of the cycle
    tau = (np.arange(10000) + 0.5) / 10000
    _, inc = geom.pair_positions(tau)
    assert inc[0].all()
    assert inc.sum(0).mean() == pytest.approx(geom.contact_ratio, abs=1e-4)


def test_table2_series_is_the_default():
    cfg = Config()
    exc = mesh_excitation(cfg)
    assert exc.source == "table2"
    tau = np.linspace(0, 1, 7)
    q = np.arange(1, 4)
    km = 32.867e7 + (np.array([6.873e7, 4.339e7, 1.999e7]) * np.cos(2 * np.pi * q * tau[:, None] + np.array([0.761, 1.521, -0.859]))).sum(1)
    np.testing.assert_allclose(mesh_stiffness(tau, exc), km, rtol=1e-14)
    eps = (np.array([2.327e-6, 0.008e-6, 0.256e-6]) * np.cos(2 * np.pi * q * tau[:, None] + np.array([0.760, 0.836, -0.840]))).sum(1)
    np.testing.assert_allclose(static_transmission_error(tau, exc), eps, rtol=1e-13, atol=1e-20)
    # derivatives used by the power balance: central differences
    h = 1e-6
    np.testing.assert_allclose(exc.stiffness_dtau(tau), (exc.stiffness(tau + h) - exc.stiffness(tau - h)) / (2 * h), rtol=1e-6)


def test_tip_relief_gap(geom):
    g = GearPair()
    assert tip_relief_gap(g, geom.pitch_position, geom) == pytest.approx(0.0, abs=1e-15)
    assert tip_relief_gap(g, geom.contact_ratio, geom) == pytest.approx(10e-6, rel=1e-12)   # pinion tip
    assert tip_relief_gap(g, 0.0, geom) == pytest.approx(10e-6, rel=1e-12)                  # gear tip (SAP)


def test_single_pair_stiffness_physics(geom):
    g = GearPair()
    s = np.linspace(0.0, geom.contact_ratio, 41)
    k = single_pair_stiffness(g, s, geom)
    # identical gears: symmetric about the mid-path; stiffest near the middle of the path
    np.testing.assert_allclose(k, k[::-1], rtol=1e-10)
    assert np.argmax(k) == 20
    # stiffness scales with face width (every term is linear in L) and with E
    k2 = single_pair_stiffness(replace(g, face_width_m=40e-3), s)
    np.testing.assert_allclose(k2, 2 * k, rtol=1e-12)
    k3 = single_pair_stiffness(replace(g, youngs_modulus_pa=2 * 207e9), s)
    np.testing.assert_allclose(k3, 2 * k, rtol=1e-12)
    # magnitude against ISO 6336-1 (method B) single stiffness c' = c'_th C_M C_R C_B for this pair:
    # q' = 0.04723 + 0.15551/z1 + 0.25791/z2 (x = 0), C_M = 0.8, C_R = 1 (solid), C_B = 0.975 -> 14.05 N/(mm um).
    # Potential-energy models with the fillet foundation are known to come out softer than ISO;
    # the band [0.5, 1.1] x c' catches a unit or factor error (measured: 0.67).
    c_iso = 0.8 * 0.975 / (0.04723 + 0.15551 / 50 + 0.25791 / 50) * 1e9   # N/m per m of face width
    assert 0.5 * c_iso < k.max() / g.face_width_m < 1.1 * c_iso


def test_load_sharing_equilibrium_and_compatibility():
    cfg = Config()
    tau = np.arange(256) / 256
    ls = load_sharing(cfg, tau)
    W = cfg.operating.torque_nm / mesh_geometry(cfg.gear).rb1_m
    np.testing.assert_allclose(ls.pair_load_n.sum(0), W, rtol=1e-12)
    assert np.all(ls.pair_load_n >= 0)
    assert np.all(ls.pair_load_n[~ls.pair_in_contact] == 0)
    loaded = ls.pair_load_n > 0
    # compatibility: each loaded pair deflects by d - g_j with its own stiffness
    lhs = ls.pair_load_n[loaded]
    rhs = (ls.pair_stiffness_n_per_m * (ls.loaded_te_m[None, :] - ls.pair_gap_m))[loaded]
    np.testing.assert_allclose(lhs, rhs, rtol=1e-10)
    np.testing.assert_array_equal(quasi_static_tooth_loads(cfg, tau), ls.pair_load_n)
    # a pair entering at the SAP takes little load (10 um relief on the gear tip), the load moves over smoothly
    assert ls.pair_load_n[0, 0] < 0.35 * W


def test_load_sharing_vs_table2_reported():
    """The comparison the issue asks for (numbers in the closing report): mesh stiffness harmonics
    agree with Table 2 to 3 %, the mean is 9 % lower (fillet foundation with an assumed bore);
    the loaded static TE of the model fluctuates more (p-p 7.2 um vs 5.1 um from Table 2)."""
    c = compare_with_table2(Config(), n=1024)
    m, t = c["model_loaded_stiffness"], c["table2_stiffness"]
    assert m["mean"] == pytest.approx(t["mean"], rel=0.12)
    np.testing.assert_allclose(m["amplitudes"], t["amplitudes"], rtol=0.03)
    te_m, te_t = c["model_loaded_te"], c["table2_loaded_te"]
    # both are static deflections of order W / k0 ~ 15-21 um with a few um of fluctuation
    assert 10e-6 < te_t["mean"] < te_m["mean"] < 25e-6
    assert te_m["peak_to_peak"] > te_t["peak_to_peak"]


def test_load_sharing_source_reproduces_the_model_te():
    cfg = Config(excitation=MeshExcitation(source="load_sharing"))
    exc = mesh_excitation(cfg)
    assert exc.source == "load_sharing"
    tau = np.arange(2048) / 2048
    ls = load_sharing(cfg, tau)
    te = ls.mesh_force_n / exc.stiffness(tau) + exc.static_te(tau)
    # 10-harmonic fits of discontinuous km and eps_s (Gibbs ringing, and W/km is non-linear in km):
    # agreement in the mean to 1 % (measured 0.26 %) and in the rms fluctuation to 5 %
    assert te.mean() == pytest.approx(ls.loaded_te_m.mean(), rel=1e-2)
    assert te.std() == pytest.approx(ls.loaded_te_m.std(), rel=0.05)
