"""The Newton-Krylov solver with the distributive band preconditioner (core/ehl/distributive.py,
ehl.linear_solver "distributive"): its pieces against dense references, and its rough windows
against the dense-LU path on the same discrete equations. Small grids and a few steps."""
from __future__ import annotations

import dataclasses
import re
import numpy as np
import pytest

from tribodyn.core import ehl, hertz
from tribodyn.core.config import Config, EHLOptions, GearPair, Roughness
from tribodyn.core.ehl import distributive as dist
from tribodyn.core.ehl import distributive_krylov as dk
from tribodyn.core.ehl import fields as fd
from tribodyn.core.ehl import fischer_burmeister as fbm
from tribodyn.core.ehl import kernels as kern
from tribodyn.core.ehl import kernels_dense as kd
from tribodyn.core.ehl.grid import Grid
from tribodyn.core.ehl.solver import StepSolver
from tribodyn.core.errors import ConvergenceError

GEAR = GearPair()
LUB90 = Config().lubricant_state()
TUNING = ehl.EHLTuning()
HC = fbm.GAP_SCALE * ehl.CONTACT_FILM_M


def rough_window(linear_solver, rq_m=0.66e-6, window=(0.86, 0.875), grid_points=256, max_dx_m=3e-6,
                 step_solver=StepSolver, **options):
    kin = ehl.example_kinematics(3000.0, window=window, points=11)
    opts = EHLOptions(grid_points=grid_points, max_dx_m=max_dx_m, linear_solver=linear_solver, **options)
    return ehl.solve_engagement(kin, LUB90, Roughness.from_rq(rq_m), GEAR, opts, keep_states=True,
                                step_solver=step_solver)


@pytest.fixture(scope="module")
def newton_state():
    """A Newton iterate of a rough step: the solver and state handed to a step in the window
    (the previous solution under the moved roughness, so asperities interpenetrate and gap-branch
    nodes take part), with the fill fractions perturbed off 1 so partly filled nodes do too."""
    seen = {}

    class Spy(StepSolver):
        def solve(self, p, h0, st, where, *a, theta=None, travel_nodes=0.0, **k):
            if where.startswith("time step 6 ") and "p" not in seen:
                seen.update(solver=self, p=p.copy(), h0=h0, theta=theta.copy(), st=st, travel=travel_nodes)
            return super().solve(p, h0, st, where, *a, theta=theta, travel_nodes=travel_nodes, **k)
    rough_window("dense", step_solver=Spy)
    S, st = seen["solver"], seen["st"]
    n = S.grid.n
    p = fbm.close_gaps(S, fd.transport(seen["p"], seen["travel"]), seen["h0"], st)
    theta = np.minimum(seen["theta"], 1.0) - 0.05 * np.random.default_rng(3).random(n)
    theta[0] = theta[-1] = 1.0
    F, resid, da, db, gap = fbm.fb_system(S, p, seen["h0"], theta, st)
    ap, ah, tsub, tdiag = fbm.fb_bands(S, p, F, st)
    G, isgap, a1, b1, a_part, t_part = kern.reduce_system(resid, da, db, gap)
    return dict(S=S, st=st, n=n, p=p, h0=seen["h0"], theta=theta, F=F, resid=resid, da=da, db=db, gap=gap, ap=ap, ah=ah,
                tsub=tsub, tdiag=tdiag, G=G, isgap=isgap, a1=a1, b1=b1)


def dense_jacobian(s):
    """The reduced Newton matrix (unscaled) assembled densely by kernels_dense.fb_jacobian."""
    S, n, G = s["S"], s["n"], s["G"]
    k = G.shape[0]
    m = n + k + 1
    J = np.empty((m, m))
    rs = kd.fb_jacobian(s["ap"], s["ah"], S.grid.kern, s["tsub"], s["tdiag"], s["a1"], s["b1"], G, s["da"], s["db"],
                        np.arange(n), S.grid.dx / s["st"].w, S.p_scale, S.h_scale, HC, J, np.empty(n), np.empty(n))
    return J / rs[:, None]


def distribution_matrix(s, elig):
    """D (m x m): t = D s on the distributed nodes, identity on w and z."""
    n, k = s["n"], s["G"].shape[0]
    D = np.eye(n + k + 1)
    for j in range(n):
        if elig[j]:
            if j > 0 and elig[j - 1]:
                D[j - 1, j] = -0.5
            if j < n - 1 and elig[j + 1]:
                D[j + 1, j] = -0.5
    return D


def pieces(s):
    """Row scales, distribution, the band (before its LU) and the border of the preconditioner."""
    S, n, G = s["S"], s["n"], s["G"]
    k = G.shape[0]
    q = TUNING.distributive_band
    W = max(q + 1, 3)
    hc = HC
    dxw = S.grid.dx / s["st"].w
    Jt = np.empty((n, 2 * W + 1))
    dk.band_rows(s["ap"], s["ah"], S.grid.kern, s["tsub"], s["tdiag"], s["a1"], s["b1"], S.p_scale, W, Jt)
    rs = np.empty(n + k + 1)
    dk.row_scales(s["ah"], S.grid.kern, s["tsub"], s["tdiag"], G, s["da"], s["db"], S.p_scale, S.h_scale, hc, dxw,
                    Jt, W, rs)
    elig, pos = dk.distribution(s["b1"], G, n)
    cl, cr = dk.distribution_weights(elig)
    kl = 2 * q + 1
    AB = np.empty((n + k, 3 * kl + 1))
    dk.preconditioner_band(s["ah"], S.grid.kern, s["tsub"], s["tdiag"], s["b1"], G, s["isgap"], s["da"], s["db"],
                             rs, S.p_scale, hc, q, cl, cr, pos, Jt, W, AB)
    c, row = dk.border(s["ah"], s["b1"], G, s["da"], rs, S.h_scale, hc, S.p_scale, dxw, cl, cr, pos)
    return dict(rs=rs, elig=elig, cl=cl, cr=cr, pos=pos, AB=AB, c=c, row=row, kl=kl, hc=hc, dxw=dxw)


def expanded(s, pos):
    """Reduced index -> expanded index (t_i at pos[i], a gap node's w right after it) and its node."""
    n, G = s["n"], s["G"]
    k = G.shape[0]
    idx = np.concatenate([pos, pos[G] + 1])
    node = np.concatenate([np.arange(n), G])
    return idx, node, n + k


def test_fft_deflection_equals_the_dense_toeplitz_product():
    # the spectrum of the circulant embedding, any length >= 2 n - 1 (a fast length or not)
    grid = ehl.Grid(2e-4, 300, hertz.effective_modulus(207e9, 0.3))
    p = np.random.default_rng(0).random(300)
    ref = grid.dense @ p
    for nfft in (grid.nfft, 2 * 300 - 1, 1024):
        out = np.empty(300)
        dk.deflect(p, dk.kernel_spectrum(grid.kern, nfft), nfft, out)
        assert np.max(np.abs(out - ref)) <= 1e-12 * np.max(np.abs(ref)), nfft


def test_fft_length_is_a_5_smooth_embedding_length():
    # the deflection's circulant length (grid.fft_length): at least 2 n - 1 (the embedding is exact,
    # test above), 5-smooth (pocketfft's fast radices), within 2x, and the grids it was measured on
    # get the lengths measured fastest (rfft + irfft, docstring): not 2430 at N 1213, 4860 at N 2424
    from tribodyn.core.ehl.grid import fft_length
    for n in (100, 256, 517, 1024, 1213, 1595, 1796, 2424, 3462, 5000):
        m = 2 * n - 1
        L = fft_length(m)
        r = L
        for f in (2, 3, 5):
            while r % f == 0:
                r //= f
        assert r == 1 and m <= L <= 2 * m, (n, L)
    assert [fft_length(2 * n - 1) for n in (1213, 2424, 1595, 1796, 3462)] == [2560, 5120, 3200, 3600, 7200]


@pytest.mark.parametrize("tau", [1.0, 0.1, 0.0])
@pytest.mark.parametrize("kl, m, half_empty", [(4, 300, False), (9, 300, False), (9, 300, True), (9, 15, False)])
def test_band_lu_with_threshold_pivoting_solves_its_band(tau, kl, m, half_empty):
    # a band with weak diagonals in places (where partial pivoting exchanges rows): every threshold
    # solves A x = b to round-off; no exchange leaves U's upper bandwidth at ku (the solve's reach).
    # kl = 9 is the default preconditioner's (band_solve keeps its chains in registers), m = 15
    # below that solve's smallest size. half_empty: only |i - j| <= 4 outside a few stretches, as the
    # distributive band away from gap nodes (the factor's multipliers end at a column's last nonzero)
    rng = np.random.default_rng(7)
    kv = 2 * kl
    A = np.zeros((m, m))
    for d in range(-kl, kl + 1):
        A += np.diag(rng.standard_normal(m - abs(d)), d)
    if half_empty:
        far = np.abs(np.subtract.outer(np.arange(m), np.arange(m))) > 4
        stretch = np.zeros(m, bool)
        stretch[40:52] = stretch[150:153] = stretch[290:] = True
        A[far & ~(stretch[:, None] | stretch[None, :])] = 0.0
    A += np.diag(np.where(rng.random(m) < 0.2, 0.05, 6.0))
    AB = np.zeros((m, 3 * kl + 1))
    for c in range(m):
        for i in range(max(0, c - kl), min(m, c + kl + 1)):
            AB[c, kv + i - c] = A[i, c]
    ipiv, top = np.empty(m, np.int64), np.empty(m, np.int64)
    reach = dk.band_factor(AB, m, kl, kl, ipiv, top, tau)
    exchanged = int(np.sum(ipiv != np.arange(m)))
    assert (reach == kl) == (exchanged == 0) and kl <= reach <= 2 * kl
    if tau == 1.0:
        assert exchanged > 0                  # the weak diagonals do make partial pivoting exchange rows
    if tau == 0.0:
        assert exchanged == 0                 # only a zero pivot would
    # U's columns start at their tops: within the reach, above the band only where rows were exchanged
    cols = np.arange(m)
    assert np.all(top >= np.maximum(cols - reach, 0)) and np.all(top <= np.maximum(cols - kl, 0))
    early = np.any((ipiv != cols) & (cols < m - kl - 1))    # an exchange with columns of U left after it
    assert np.any(top < np.maximum(cols - kl, 0)) == early
    # the solve (for kl = 9 with its chains in registers) against numpy, and U's entries above the
    # tops are zero (the solve skips them)
    b = rng.standard_normal(m)
    x = b.copy()
    dk.band_solve(AB, m, kl, kl, ipiv, top, x)
    ref = np.linalg.solve(A, b)
    assert np.max(np.abs(x - ref)) <= 1e-10 * np.max(np.abs(ref))
    for c in range(m):
        above = AB[c, max(0, 2 * kl - c):2 * kl - (c - top[c])]
        assert np.all(above == 0.0), c


def test_matrix_free_operator_is_the_dense_jacobian_product(newton_state):
    s = newton_state
    S, n, G = s["S"], s["n"], s["G"]
    assert G.shape[0] > 0                       # gap-branch unknowns are part of the check
    J = dense_jacobian(s)
    m = J.shape[0]
    v = np.random.default_rng(1).standard_normal(m)
    rs = np.random.default_rng(2).random(m) + 0.5
    y, Kdp = np.empty(m), np.empty(n)
    nfft = S.grid.nfft
    dk.jacobian_apply(v, G, s["ap"], s["ah"], s["tsub"], s["tdiag"], s["a1"], s["b1"], s["da"], s["db"], S.p_scale,
                        S.h_scale, HC, S.grid.dx / s["st"].w,
                        dk.kernel_spectrum(S.grid.kern, nfft), nfft, rs, y, Kdp)
    ref = rs * (J @ v)
    # per row against the row's own magnitude (rows differ by many decades): FFT round-off 1e-13
    scale = np.abs(rs[:, None] * J).max(axis=1) * np.abs(v).max()
    assert np.max(np.abs(y - ref) / scale) <= 1e-10
    # the pressure part's deflection, which GMRES sums into the Newton step's
    Kref = S.grid.dense @ (S.p_scale * s["b1"] * v[:n])
    assert np.max(np.abs(Kdp - Kref)) <= 1e-12 * np.abs(Kref).max()


def test_band_preconditioner_is_the_band_of_the_distributed_jacobian(newton_state):
    s = newton_state
    n, G = s["n"], s["G"]
    P = pieces(s)
    elig = P["elig"]
    assert elig.sum() > n // 4 and (~elig[1:-1]).sum() > 0     # distributed and cavitated nodes both
    JD = P["rs"][:, None] * (dense_jacobian(s) @ distribution_matrix(s, elig))
    idx, node, me = expanded(s, P["pos"])
    q, kl = TUNING.distributive_band, P["kl"]
    kv = 2 * kl
    dense_band = np.zeros((me, me))
    for c in range(me):                      # AB row c holds column c: AB[c, kv + i - c] = B[i, c]
        for i in range(max(0, c - kl), min(me, c + kl + 1)):
            dense_band[i, c] = P["AB"][c, kv + i - c]
    ref = np.zeros((me, me))
    inband = np.abs(node[:, None] - node[None, :]) <= q
    ref[np.ix_(idx, idx)] = np.where(inband, JD[:me, :me], 0.0)
    assert np.max(np.abs(dense_band - ref)) <= 1e-12 * np.abs(ref).max()
    # the bordering: the h0 column and the load row of rs * J D, exactly
    np.testing.assert_allclose(P["c"][idx], JD[:me, me], rtol=1e-12, atol=1e-15 * np.abs(JD[:me, me]).max())
    np.testing.assert_allclose(P["row"][idx], JD[me, :me], rtol=1e-12, atol=1e-15 * np.abs(JD[me, :me]).max())


def test_preconditioner_solve_and_gmres_invert_their_matrices(newton_state):
    s = newton_state
    S, n, G = s["S"], s["n"], s["G"]
    k = G.shape[0]
    P = pieces(s)
    idx, node, me = expanded(s, P["pos"])
    kl = P["kl"]
    kv = 2 * kl
    # the bordered band M (reduced ordering) from the band storage, then its factorisation's solve
    B = np.zeros((me, me))
    for c in range(me):
        for i in range(max(0, c - kl), min(me, c + kl + 1)):
            B[i, c] = P["AB"][c, kv + i - c]
    M = np.zeros((me + 1, me + 1))
    M[np.ix_(np.arange(me), np.arange(me))] = B[np.ix_(idx, idx)]
    M[:me, me] = P["c"][idx]
    M[me, :me] = P["row"][idx]
    AB = P["AB"].copy()
    ipiv, top = np.empty(me, np.int64), np.empty(me, np.int64)
    reach = dk.band_factor(AB, me, kl, kl, ipiv, top, dist.PIVOT_THRESHOLD)
    assert kl <= reach <= 2 * kl
    u = P["c"].copy()
    dk.band_solve(AB, me, kl, kl, ipiv, top, u)
    v = np.random.default_rng(4).standard_normal(me + 1)
    out = np.empty(me + 1)
    dk.precondition(v, G, P["pos"], P["cl"], P["cr"], AB, kl, ipiv, top, u, P["row"], float(P["row"] @ u), out)
    ref = distribution_matrix(s, P["elig"]) @ np.linalg.solve(M, v)
    assert np.max(np.abs(out - ref)) <= 1e-8 * np.max(np.abs(ref))
    # GMRES preconditioned by it solves the scaled Newton system to its tolerance
    J = P["rs"][:, None] * dense_jacobian(s)
    b = J @ np.random.default_rng(5).standard_normal(me + 1)
    x, Kx = np.empty(me + 1), np.empty(n)
    nfft = S.grid.nfft
    V, Z, H, *_, KZ = dk.workspace(S.grid.n, dist.GMRES_MAX, TUNING.distributive_band)
    its, ok = dk.gmres(b, x, Kx, 1e-10, dist.GMRES_MAX, dist.GMRES_CYCLES, G, s["ap"], s["ah"], s["tsub"],
                         s["tdiag"], s["a1"], s["b1"], s["da"], s["db"], S.p_scale, S.h_scale, P["hc"], P["dxw"],
                         dk.kernel_spectrum(S.grid.kern, nfft), nfft, P["rs"], P["pos"], P["cl"], P["cr"], AB, kl, ipiv, top, u,
                         P["row"], float(P["row"] @ u), V, Z, H, KZ)
    assert ok and 0 < its
    assert np.linalg.norm(J @ x - b) <= 1.01e-10 * np.linalg.norm(b)
    # the solution's deflection, summed from the Krylov vectors' (the Newton step's film takes it)
    Kref = S.grid.dense @ (S.p_scale * s["b1"] * x[:n])
    assert np.max(np.abs(Kx - Kref)) <= 1e-11 * np.abs(Kref).max()


@pytest.mark.parametrize("nonzero", [0, 1, 5, 32, 33, 400])
def test_sparse_deflection_is_the_toeplitz_product(nonzero):
    # from x's columns up to the limit, by FFT above it: both the dense Toeplitz product
    grid = Grid(2e-4, 512, 2.3e11)
    rng = np.random.default_rng(nonzero)
    x = np.zeros(grid.n)
    x[rng.choice(grid.n, nonzero, replace=False)] = rng.standard_normal(nonzero) * 1e9
    out = np.full(grid.n, np.nan)
    fft = dk.deflect_sparse(x, grid.kern, grid.kf, grid.nfft, out, dist.DIRECT_DEFLECTION_MAX)
    assert fft == (nonzero > dist.DIRECT_DEFLECTION_MAX)
    ref = grid.dense @ x
    assert np.max(np.abs(out - ref)) <= 1e-12 * max(np.abs(ref).max(), 1e-300)


@pytest.mark.parametrize("rq_m, window", [(0.66e-6, (0.86, 0.875)), (0.3e-6, (0.86, 0.875)), (0.66e-6, (0.15, 0.165))])
def test_distributive_solver_gives_the_dense_engagement(rq_m, window):
    # the same discrete equations and Newton tolerance (max |dp| < 1e-7 p_H): the per-step roots
    # agree to the tolerance of the two iterations' last steps (asserted 1e-5 p_H), the outputs to
    # 1e-4 of each step's value (a floor of 1e-3 of the window's peak where a force crosses zero)
    ref = rough_window("dense", rq_m, window)
    new = rough_window("distributive", rq_m, window)
    assert new.grid_points == ref.grid_points and np.array_equal(new.time_s, ref.time_s)
    assert not np.any(ref.step_splits) and not np.any(new.step_splits)
    assert not [s for s in new.notes if "failed" in s or "active set" in s or "other" in s], new.notes
    on = ref.in_contact
    ph = np.max(ref.p_max_pa)
    dp = np.abs(new.states.p_pa[on].astype(float) - ref.states.p_pa[on].astype(float)).max(axis=1) / ph
    assert np.max(dp) <= 1e-5
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "rolling_friction_n", "asperity_load_fraction"):
        a, b = getattr(new, name)[on], getattr(ref, name)[on]
        den = np.maximum(np.maximum(np.abs(b), 1e-3 * np.abs(b).max()), 1e-300)
        assert np.max(np.abs(a - b) / den) <= 1e-4, name
    assert np.max(new.load_balance_error[on]) < TUNING.tol_load


def test_contact_open_width_is_part_of_the_equations_every_solver_solves():
    # ehl.contact_open_width (the faces' openness band, 0 at h_c to 1 at (1 + w) h_c) changes the
    # discrete equations, not how they are solved: the dense and the distributive step reach the same
    # roots with w = 2.5 (1e-5 p_H, as above), and those are not the default band's roots
    ref = rough_window("dense", contact_open_width=2.5)
    new = rough_window("distributive", contact_open_width=2.5)
    base = rough_window("distributive")
    on = ref.in_contact
    ph = np.max(ref.p_max_pa)
    gap = lambda a, b: np.abs(a.states.p_pa[on].astype(float) - b.states.p_pa[on].astype(float)).max() / ph  # noqa: E731
    assert not np.any(ref.step_splits) and not np.any(new.step_splits)
    assert gap(new, ref) <= 1e-5
    # and the band reaches the outputs (pressures and friction)
    assert gap(base, ref) > 1e-3
    assert np.max(np.abs(base.sliding_friction_n[on] - ref.sliding_friction_n[on])) > 1e-3 * np.abs(ref.sliding_friction_n).max()


def test_distributive_on_a_smooth_engagement_keeps_the_active_set_choice():
    # smooth films use the active set, which the distributive solver does not serve: "auto"'s choice
    kin = ehl.example_kinematics(3000.0, window=(0.30, 0.31), points=11)
    opts = lambda ls: EHLOptions(grid_points=320, linear_solver=ls)  # noqa: E731
    a = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, opts("distributive"))
    b = ehl.solve_engagement(kin, LUB90, Roughness(), GEAR, opts("auto"))
    assert a.complementarity == "active_set"
    np.testing.assert_array_equal(a.sliding_friction_n, b.sliding_friction_n)


def test_a_step_that_does_not_converge_raises_where(newton_state):
    s = newton_state
    with pytest.raises(ConvergenceError, match="did not converge in 2 iterations") as e:
        dist.newton_step(s["S"], s["p"].copy(), s["h0"], s["theta"].copy(), s["st"],
                         "time step 6 (check)", 2)
    assert "time step 6" in str(e.value)


@pytest.fixture(scope="module")
def distributive_window():
    return rough_window("distributive")


@pytest.mark.parametrize("failing", [0, 1, 2])
def test_a_step_the_default_newton_control_cannot_solve_gets_the_fallback_globalisations(
        monkeypatch, distributive_window, failing):
    # the default globalisation (and the first `failing` fallbacks) made to fail at one time step from
    # both starts: the fallbacks are tried in order from the plain start and the first that converges
    # solves the step, without a split and noted, at the root the default finds (the same equations);
    # with every fallback failing the step is split as before
    ref = distributive_window
    real = dist.newton_step
    tried = []

    def newton_step(S, p, h0, theta, st, where, max_iter, globalisation=None, **kw):
        mine = where.startswith("time step 6 ") and "substep" not in where and "after split" not in where
        if mine and (globalisation is None or dist.FALLBACK_GLOBALISATIONS.index(globalisation) < failing):
            tried.append((globalisation, False))
            raise ConvergenceError(where, 1.0, "made to fail")
        try:
            out = real(S, p, h0, theta, st, where, max_iter, globalisation=globalisation, **kw)
        except ConvergenceError:
            if mine:
                tried.append((globalisation, False))
            raise
        if mine:
            tried.append((globalisation, True))
        return out

    monkeypatch.setattr(dist, "newton_step", newton_step)
    new = rough_window("distributive")
    fallbacks = list(dist.FALLBACK_GLOBALISATIONS)
    assert [g for g, _ in tried[:2]] == [None, None]          # the predicted start, then the plain one
    assert [g for g, _ in tried[2:]] == [g for g in fallbacks for _ in range(2)][:len(tried) - 2]   # both starts each
    solved = [g for g, ok in tried if ok]
    on = ref.in_contact
    dp = np.abs(new.states.p_pa[on].astype(float) - ref.states.p_pa[on].astype(float)).max() / np.max(ref.p_max_pa)
    if failing < len(fallbacks):
        assert solved and fallbacks.index(solved[0]) >= failing and tried[-1] == (solved[0], True), (tried, new.notes)
        assert not np.any(new.step_splits)
        assert any(s.startswith("1 time steps solved only with the distributive kernel's fallback") for s in new.notes)
        assert dp <= 1e-5
    else:
        assert not solved and len(tried) == 2 + 2 * len(fallbacks)
        assert new.step_splits[6] > 0 and not any("fallback globalisations" in s for s in new.notes)


def _march(changes, tuning, travel=2.0):
    """Feed fischer_burmeister.extrapolate a sequence of solved states q_k = carried q_k-1 + changes[k]
    (p, theta, h0 alike) and return each step's prediction with the state it predicted."""
    from types import SimpleNamespace
    n = changes[0].shape[0]
    S = SimpleNamespace(fb_history=None, tuning=tuning)
    x = np.arange(n)
    p = 1e8 * (1.5 + np.sin(x / 7.0))
    th = np.full(n, 0.5)
    h0 = 1e-7
    out = []
    for dq in changes:
        pt, tt = fd.transport(p, travel), fd.transport(th, travel)
        pe, te, he = fbm.extrapolate(S, p, th, h0, pt, tt, travel)
        p, th, h0 = pt + 1e7 * dq, tt + 1e-2 * dq, h0 + 1e-9 * dq.mean()
        out.append((pe, te, he, p, th, h0))
        S.fb_history["out"] = (p, h0, SimpleNamespace(theta=th))
    return out


@pytest.mark.parametrize("last_step", ["given", "none", "zero"])
@pytest.mark.parametrize("fit", [True, False])
def test_the_extrapolated_start_kernel_is_the_numpy_formula(last_step, fit):
    # kernels.extrapolated_start against extrapolate's formula in numpy (its former implementation):
    # the same numbers, for a last step given, absent (the first extrapolation) and zero
    from tribodyn.core.ehl import kernels as kn
    rng = np.random.default_rng(11)
    n = 300
    pt, tt, lp, lt, gp, gt, bp, bt = (rng.random(n) for _ in range(8))
    pt -= 0.3                                              # some predicted pressures clip at 0
    tt += 0.5                                              # some fill fractions clip at 1
    # a last step twice the change seen since, plus noise: weights near 1/2
    given = (2.0 * (gp - bp) + 0.1 * rng.standard_normal(n), 2.0 * (gt - bt) + 0.1 * rng.standard_normal(n))
    e = {"given": given, "none": (np.empty(0), np.empty(0)),
         "zero": (np.zeros(n), np.zeros(n))}[last_step]
    pe, te, sp, st, ap, at = kn.extrapolated_start(pt, tt, lp, lt, 2.7, gp, gt, bp, bt, e[0], e[1], fit)
    ref_sp, ref_st = pt - fd.transport(lp, 2.7), tt - fd.transport(lt, 2.7)

    def weight(got, base, ej):
        ee = float(np.dot(ej, ej)) if ej.size else 0.0
        return min(1.0, max(0.0, float(np.dot(got - base, ej)) / ee)) if ee > 0 else 0.0
    ref_ap, ref_at = (weight(gp, bp, e[0]), weight(gt, bt, e[1])) if fit else (1.0, 1.0)
    ref_pe, ref_te = np.maximum(pt + ref_ap * ref_sp, 0.0), np.clip(tt + ref_at * ref_st, 0.0, 1.0)
    ref_pe[[0, -1]], ref_te[[0, -1]] = 0.0, 1.0
    assert (ap, at) == (ref_ap, ref_at)
    if last_step == "given" and fit:
        assert 0.4 < ap < 0.6 and 0.4 < at < 0.6
    for a, b in ((pe, ref_pe), (te, ref_te), (sp, ref_sp), (st, ref_st)):
        assert np.array_equal(a, b)
    assert np.any(pe == 0.0) and np.any(te == 1.0)


def test_extrapolation_follows_a_persistent_change_and_ignores_a_random_one():
    # a change that persists in the frame moving with the surfaces is predicted (the fitted weight
    # is 1 from the third step on); an uncorrelated one leaves the carried state as it is
    n = 200
    bump = np.exp(-((np.arange(n) - 100.0) / 9.0) ** 2)
    steady = [fd.transport(bump, 2.0 * k) for k in range(6)]           # moves with the frame
    out = _march(steady, ehl.EHLTuning(fb_extrapolate=True))
    for pe, te, he, p, th, h0 in out[3:]:
        inner = slice(10, n - 10)                                     # away from the carried ends
        assert np.max(np.abs(pe - p)[inner]) <= 1e-9 * np.max(p)
        assert np.max(np.abs(te - th)[inner]) <= 1e-9
        assert abs(he - h0) <= 1e-9 * h0
    rng = np.random.default_rng(7)
    noise = [rng.standard_normal(n) for _ in range(6)]
    carried = _march(noise, ehl.EHLTuning(fb_extrapolate=True))
    fixed = _march(noise, ehl.EHLTuning(fb_extrapolate=True, fb_extrapolate_fit=False))
    err = lambda o: np.mean([np.linalg.norm((pe - p)[10:-10]) for pe, te, he, p, th, h0 in o[2:]])  # noqa: E731
    # measured 0.71 (alpha = 1 adds a second, independent change of the same size: sqrt 2)
    assert err(carried) < 0.85 * err(fixed)


def test_the_distributive_default_with_and_without_its_predictor_gives_the_same_roots():
    # the extrapolated start and the monotone acceptance change the path, not the equations
    tu_plain = ehl.EHLTuning(fb_extrapolate=False, distributive_monotone_from=10**6)
    kin = ehl.example_kinematics(3000.0, window=(0.86, 0.875), points=11)
    opts = EHLOptions(grid_points=256, max_dx_m=3e-6, linear_solver="distributive")
    a = ehl.solve_engagement(kin, LUB90, Roughness.from_rq(0.66e-6), GEAR, opts, keep_states=True)
    b = ehl.solve_engagement(kin, LUB90, Roughness.from_rq(0.66e-6), GEAR, opts, keep_states=True, tuning=tu_plain)
    assert not np.any(a.step_splits) and not np.any(b.step_splits)
    on = a.in_contact
    assert np.max(np.abs(a.states.p_pa[on].astype(float) - b.states.p_pa[on].astype(float))) <= 1e-5 * a.p_max_pa.max()


@pytest.fixture(scope="module")
def time_step_starts():
    """The starts (S, p, h0, theta, st, where) that a rough window's time steps gave
    distributive.newton_step."""
    starts = []
    step = dist.newton_step

    def spy(S, p, h0, theta, st, where, max_iter, **kw):
        if re.fullmatch(r"time step \d+ \(t = [^)]*\)", where):
            starts.append((S, p.copy(), h0, theta.copy(), st, where))
        return step(S, p, h0, theta, st, where, max_iter, **kw)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(dist, "newton_step", spy)
        rough_window("distributive", grid_points=512, max_dx_m=1.5e-6)
    assert len(starts) >= 6
    return starts


def solve_start(start, **tuning):
    """distributive.newton_step from a recorded start with the tuning changed -> (its result, the
    preconditioner factorisations it took)."""
    S, p, h0, theta, st, where = start
    home, before = S.tuning, S.n_factor
    S.tuning = dataclasses.replace(home, **tuning)
    try:
        out = dist.newton_step(S, p.copy(), h0, theta.copy(), st, where, 200)
    finally:
        S.tuning = home
    return out, S.n_factor - before


def test_the_contraction_test_stops_earlier_at_the_same_roots(time_step_starts):
    # distributive_error_estimate only adds an exit (theta / (1 - theta) |step| < tol_dp, no branch
    # change) to the same iteration: from the same starts it never stops later, on some steps sooner,
    # and within tol_dp of the strict root
    saved = 0
    for start in time_step_starts:
        S, where = start[0], start[-1]
        ((pa, ha, _, ia, *_), _), ((pb, hb, _, ib, *_), _) = (solve_start(start, distributive_error_estimate=est)
                                                            for est in (True, False))
        assert ia <= ib, where
        saved += ib - ia
        # the strict root is the estimate's iterate plus steps below tol_dp (1e-7 p_H) each
        assert np.max(np.abs(pa - pb)) <= 2 * S.tuning.tol_dp * S.p_scale, where
        assert abs(ha - hb) <= 1e-6 * abs(hb), where
    assert saved > 0


def test_the_steady_start_tries_the_kernel_then_the_direct_solver(monkeypatch):
    # the steady start (inv_dt 0) goes to the distributive kernel told to give up at its first
    # unconverged GMRES (where the band does not capture the system, N 2048 at the pitch); the time
    # steps and ramp pseudo-steps go to it without that stop. Given up, the direct solver takes the
    # start, says so in the notes, and the engagement is the same to the Newton tolerance.
    seen = []
    kernel = dist.fb_newton_krylov

    def spy(*a):
        seen.append((a[9], a[-1]))           # inv_dt, stop_on_linear_failure (the last argument)
        return kernel(*a)
    monkeypatch.setattr(dist, "fb_newton_krylov", spy)
    res = rough_window("distributive")
    steady = [stop for inv_dt, stop in seen if inv_dt == 0.0]
    assert steady == [True]
    assert all(not stop for inv_dt, stop in seen if inv_dt > 0.0)
    assert len(seen) >= np.count_nonzero(res.in_contact) - 1 + TUNING.rough_ramp + 1
    assert not any("steady starts by the direct solver" in n for n in res.notes)

    def gives_up_at_the_start(*a):
        out = kernel(*a)
        return (False,) + tuple(out[1:]) if a[9] == 0.0 else out
    monkeypatch.setattr(dist, "fb_newton_krylov", gives_up_at_the_start)
    direct = rough_window("distributive")
    assert any(n.startswith("1 steady starts by the direct solver") for n in direct.notes), direct.notes
    for name in ("sliding_friction_n", "mesh_damping_ns_per_m", "rolling_friction_n", "asperity_load_fraction"):
        a, b = getattr(res, name), getattr(direct, name)
        # two paths to the same roots (tol_dp 1e-7 p_H): the outputs agree far inside 1e-4 of their peak
        assert np.max(np.abs(a - b)) <= 1e-4 * np.max(np.abs(b)), name


def test_the_kept_preconditioner_serves_near_convergence_at_the_same_roots(time_step_starts):
    # distributive_reuse_preconditioner keeps the last factored band for Newton steps after a step
    # below REUSE_BELOW p_H with no branch change (the same Jacobian in GMRES, only its
    # preconditioner older): from the same starts fewer factorisations than Newton steps, roots
    # within the Newton tolerance of those built every step, and every step factors at least once
    kept = 0
    for start in time_step_starts:
        S, where = start[0], start[-1]
        ((pa, ha, _, ia, *_), fa), ((pb, hb, _, ib, *_), fb) = (
            solve_start(start, distributive_reuse_preconditioner=reuse) for reuse in (True, False))
        assert fb == ib and 1 <= fa <= ia, where
        kept += ia - fa
        assert np.max(np.abs(pa - pb)) <= 2 * S.tuning.tol_dp * S.p_scale, where
        assert abs(ha - hb) <= 1e-6 * abs(hb), where
    assert kept > 0


def test_eight_way_reductions_are_the_sums():
    # distributive_krylov.dot, total and scaled_norm add in eight partial sums (a sequential sum is a
    # chain of dependent additions): every length, including the tails below a multiple of eight,
    # against math.fsum (exactly rounded); round-off only, asserted 1e-13 relative
    import math

    from tribodyn.core.ehl.distributive_krylov import dot, scaled_norm, total
    rng = np.random.default_rng(5)
    for m in list(range(0, 18)) + [1031]:
        a, b = rng.standard_normal(m + 3), rng.standard_normal(m + 3)
        ref = math.fsum(a[:m] * b[:m])
        scale = math.fsum(np.abs(a[:m] * b[:m])) + 1e-300
        assert abs(dot(a, b, m) - ref) <= 1e-13 * scale, m
        assert abs(total(a[:m]) - math.fsum(a[:m])) <= 1e-13 * (math.fsum(np.abs(a[:m])) + 1e-300), m
        norm = math.sqrt(math.fsum((a[:m] * b[:m]) ** 2))
        assert abs(scaled_norm(a[:m], b[:m]) - norm) <= 1e-13 * norm, m
