"""The Eq. 12 loop on a reduced grid: convergence, honesty, uncoupled limit, executor independence,
and the trends of DESIGN §2. The full-resolution runs are `bench/bench_coupled.py` and
`tribodyn report`; both use these same functions."""
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from tribodyn.core.config import load_config
from tribodyn.core.coupling import mesh_force_residual, solve_coupled, solve_uncoupled
from tribodyn.core.dynamics import solve_periodic
from tribodyn.core.exchange import PairLubrication
from tribodyn.core.study import BLAS_THREAD_VARIABLES, coupled_point, coupled_sweep, default_executor

# Reduced grid: 64 mesh positions, 128 EHL nodes; the benchmark and `tribodyn report` run finer
# grids through the same functions. Rough coupled points keep the EHL time step rule
# dt = dx / max|u| (~930-1170 steps an engagement here) and allow at most 5 EHL feedbacks (ROUGH).
# ehl.rough_cells_per_step 1 (the default is 2): on these 8 um cells 2 cells a step would move the
# roughness 16 um a step, past its 10 um correlation length (docs/performance.md)
SMALL = {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64, "ehl.rough_cells_per_step": 1.0}


def small(f_hz=3000.0, rq_um=0.0, t_c=90.0, **extra):
    ov = dict(SMALL, **{"operating.mesh_frequency_hz": f_hz, "operating.temperature_c": t_c}, **extra)
    if rq_um > 0:
        ov.update({"roughness.kind": "synthetic", "roughness.rq_m": rq_um * 1e-6})
    return load_config(None, ov)


@pytest.fixture(scope="module")
def solved():
    """Coupled smooth points reused by several tests (computed once)."""
    return {(f, 0.0): solve_coupled(small(f)) for f in (1450.0, 2150.0, 3000.0)}


# ---------------------------------------------------------------------------------------------
# Rough surfaces (synthetic, seed 2013, correlation length 10 um) on the reduced grid, with the EHL
# time step rule (dt = dx / max|u|: the faster roughness moves at most one cell a step), the
# Fischer-Burmeister complementarity (the default for rough surfaces: mass-conserving cavitation,
# contacts closed to h_c) and at most 8 EHL feedbacks (ROUGH). max_dx_m 8e-6 raises the EHL grid to N = 153
# at 3000 Hz and 179 at 1450 Hz; N = 128 at 2150 and 1700 Hz. 5-45 s a feedback, one BLAS thread.
#
# The plain Eq. 12 loop converges here in 2-6 feedbacks because every feedback keeps the first
# one's EHL grid and time steps (ehl.EngagementDiscretization) and the roughness is anchored at the
# start of contact: otherwise the map jumps by the discretisation error between feedbacks and the
# loop stalls at 1e-4 .. 3e-3 (test_the_loop_iterates_one_discrete_map below; docs/performance.md).
ROUGH = {"coupling.max_iterations": 8}


class NotConverged(AssertionError):
    """The Eq. 12 loop used its iterations without reaching the tolerance (reported honestly)."""


class CoupledPoints:
    """Coupled points at the ROUGH settings, each solved once per module on a pool of 2 spawned
    processes with one BLAS thread each (the machine's 2 cores; multithreaded OpenBLAS on a busy
    2-core machine measured 40x slower: 100 s instead of 2.4 s for two rough feedbacks). A point's
    future keeps its outcome: `result()` returns the CoupledResult or raises the point's
    ConvergenceError again in every test that asks for it."""

    def __init__(self, pool):
        self.pool, self.futures = pool, {}

    def submit(self, f_hz, rq_um, t_c=90.0):
        key = (f_hz, rq_um, t_c)
        if key not in self.futures:
            self.futures[key] = self.pool.submit(solve_coupled, small(f_hz, rq_um, t_c, **ROUGH))
        return self.futures[key]

    def converged(self, f_hz, rq_um, t_c=90.0):
        r = self.submit(f_hz, rq_um, t_c).result()
        if not r.converged:
            # honesty (a real failure if broken): not converged means the residual is still above
            # the tolerance after every allowed iteration, and the summary says so
            assert r.iterations == ROUGH["coupling.max_iterations"] == len(r.residual_history), (f_hz, rq_um, t_c)
            assert r.residual >= r.tolerance and r.summary()["converged"] is False
            s = r.summary()
            raise NotConverged(f"{(f_hz, rq_um, t_c)}: Eq. 12 residuals {[f'{x:.1e}' for x in r.residual_history]}; "
                               f"last fbx_rms {s['fbx_rms_n']:.4g} N, cm_max {s['cm_max_ns_per_m']:.4g} N s/m")
        return r


# the points the tests below reach today, slowest first (others are submitted when asked for)
EAGER = [(1700.0, 0.3), (1450.0, 0.3), (3000.0, 0.66), (2150.0, 0.3), (1700.0, 0.3, 60.0),
         (3000.0, 0.3), (1700.0, 0.3, 30.0), (1700.0, 0.0), (3000.0, 0.0)]
# the slow tier (`make test-slow`, also run by .ci/run): 1700 Hz Rq 0.66 needs 6 feedbacks, 202 s in
# the pool, about as long as all the points above on 2 workers; the default suite leaves it out
SLOW_POINT = (1700.0, 0.66)
slow = pytest.mark.slow


@pytest.fixture(scope="module")
def points(request):
    # submit ahead what the selected tiers ask for, slowest first (any other point when asked for)
    slow_marks = [bool(item.get_closest_marker("slow")) for item in request.session.items
                  if item.module is request.module]
    eager = ([SLOW_POINT] if any(slow_marks) else []) + (EAGER if not all(slow_marks) else [])
    with pytest.MonkeyPatch.context() as mp:   # the 2 workers are spawned by the first 2 submits
        for name in BLAS_THREAD_VARIABLES:      # set here so that they are undone afterwards
            mp.setenv(name, "1")
        pool = default_executor(2)
        pts = CoupledPoints(pool)
        for key in eager:
            pts.submit(*key)
    yield pts
    pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.parametrize("f_hz, rq_um, t_c", [
    (1450.0, 0.0, 90.0), (2150.0, 0.0, 90.0), (3000.0, 0.0, 90.0),
    (1700.0, 0.3, 30.0), (1700.0, 0.3, 60.0), (1700.0, 0.3, 90.0), (2150.0, 0.3, 90.0), (3000.0, 0.3, 90.0),
    (3000.0, 0.66, 90.0), (1450.0, 0.3, 90.0), pytest.param(1700.0, 0.66, 90.0, marks=slow),
])
def test_loop_converges_below_tolerance(request, solved, f_hz, rq_um, t_c):
    r = solved[(f_hz, rq_um)] if rq_um == 0 else request.getfixturevalue("points").converged(f_hz, rq_um, t_c)
    assert r.converged, r.residual_history
    assert r.residual < 1e-5 and r.residual == r.residual_history[-1]
    assert r.iterations == len(r.residual_history) >= 1
    # the converged residual really is Eq. 12 on the last two dynamics solutions: re-solving with the
    # final lubrication reproduces the final mesh force within the tolerance
    again = solve_periodic(r.config, r.lubrication, initial_state=r.dynamics.initial_state)
    assert mesh_force_residual(again.mesh_force_n, r.dynamics.mesh_force_n) < 1e-5


# DESIGN §2 trends on converged points, all at the ROUGH settings (the smooth references too, so
# that only the roughness or the temperature differs). Smooth references (converged): 1700 Hz
# fbx_rms 14.54 N, cm_max 2.79 N s/m; 3000 Hz fbx_rms 0.70 N, cm_max 3.76 N s/m.

def test_mesh_damping_at_3000hz_larger_for_rough_than_smooth(points):
    smooth = points.converged(3000.0, 0.0).summary()["cm_max_ns_per_m"]
    rough = {rq: points.converged(3000.0, rq).summary()["cm_max_ns_per_m"] for rq in (0.3, 0.66)}
    # DESIGN §2: peak cm ~100 N s/m smooth, ~3000 N s/m at Rq 0.66 (30x). Measured: Rq 0.3 63.5,
    # Rq 0.66 104.3 vs smooth 3.76 N s/m (17x, 28x): the films of 5-10 nm between the asperities and
    # the contacts dominate Eq. 10c's sum of eta*/h. (The smooth value is 25x below the paper's,
    # docs/report.) Asserted: rough at least 5x smooth, both roughnesses
    for rq, cm in rough.items():
        assert cm > 5.0 * smooth, (rq, cm, smooth)


def test_fbx_at_1700hz_rises_with_roughness(points):
    fbx = [points.converged(1700.0, rq).summary()["fbx_rms_n"] for rq in (0.0, 0.3)]
    # DESIGN §2: Fbx rms near its 1700 Hz resonance rises with roughness. Measured: smooth 14.54 N,
    # Rq 0.3 96.5 N (converged). Asserted: the rough one above twice the smooth one (boundary
    # friction at the contacts forces the transverse motion). Rq 0.66: the slow tier, below
    assert fbx[1] > 2.0 * fbx[0], fbx


@slow
def test_fbx_at_1700hz_rises_further_at_rq_0p66(points):
    fbx = [points.converged(1700.0, rq).summary()["fbx_rms_n"] for rq in (0.3, 0.66)]
    # as above, one roughness further: measured Rq 0.3 96.5 N, Rq 0.66 912 N. Asserted: twice
    assert fbx[1] > 2.0 * fbx[0], fbx


def test_fbx_at_1700hz_lowest_at_60c_for_rq_0p3(points):
    fbx = {t: points.converged(1700.0, 0.3, t).summary()["fbx_rms_n"] for t in (30.0, 60.0, 90.0)}
    # DESIGN §2: at Rq 0.3 Fbx rms falls from 30 C to 60 C and rises again at 90 C. Measured: 30 C
    # 185.7 N, 60 C 78.2 N, 90 C 96.5 N. Asserted: 60 C below both by 10 %
    assert fbx[60.0] < 0.9 * fbx[30.0] and fbx[60.0] < 0.9 * fbx[90.0], fbx


def test_not_converged_is_reported_as_such():
    cfg = small(3000.0, **{"coupling.max_iterations": 1, "coupling.tolerance": 1e-12})
    r = solve_coupled(cfg)
    assert not r.converged and r.iterations == 1 and r.residual > 1e-12
    assert r.summary()["converged"] is False and len(r.summary()["residual_history"]) == 1


def test_relaxation_reaches_the_same_point(solved):
    base = solved[(3000.0, 0.0)]
    r = solve_coupled(small(3000.0, **{"coupling.relaxation": 0.6}))
    assert r.converged
    # both are within 1e-5 of the fixed point in Eq. 12's measure
    assert mesh_force_residual(r.dynamics.mesh_force_n, base.dynamics.mesh_force_n) < 3e-5


def test_uncoupled_reproduces_dynamics_exactly():
    cfg = small(1450.0)
    ref = solve_periodic(cfg)
    un = solve_uncoupled(cfg)
    zero = solve_periodic(cfg, PairLubrication.zero(np.linspace(0, 1.7, 50)))
    for a in (un.dynamics, zero):
        np.testing.assert_array_equal(a.dte_m, ref.dte_m)
        np.testing.assert_array_equal(a.fbx1_n, ref.fbx1_n)
    assert un.summary()["dte_rms_m"] == ref.summary()["dte_rms_m"]


def _sig(results):
    return ([len(r.residual_history) for r in results], np.concatenate([r.residual_history for r in results]),
            np.array([[r.summary()["dte_rms_m"], r.summary()["fbx_rms_n"], r.summary()["fby_rms_n"]] for r in results]))


def assert_same(a, b):
    """Equal to round-off: Dask workers pin BLAS to one thread while a process pool may use several,
    which reorders the LU's sums (measured ~1e-13 relative in the rms values). Same iteration
    counts; rms to 1e-9 relative; Eq. 12 residuals to 1e-12 absolute (the converged residual is a
    difference of nearly equal forces, ~1e-8, so its own relative round-off is larger; the
    tolerance it is compared with is 1e-5)."""
    (na, ra, ma), (nb, rb, mb) = _sig(a), _sig(b)
    assert na == nb
    np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ma, mb, rtol=1e-9, atol=0)


def test_sweep_independent_of_executor_workers_and_order():
    cfg = small()
    freqs = [1600.0, 1700.0, 1800.0]
    with ProcessPoolExecutor(1) as one, ProcessPoolExecutor(2) as two:
        a = coupled_sweep(cfg, freqs, executor=one)
        b = coupled_sweep(cfg, freqs, executor=two)
    with ThreadPoolExecutor(2) as th:
        c = coupled_sweep(cfg, freqs, executor=th)
    assert_same(a.results, b.results)
    assert_same(a.results, c.results)
    # order of the points (beyond continuation seeds): solve them in reverse from the same seeds
    from tribodyn.core.sweep import restart_state, run_sweep, uncoupled_point, with_frequency
    seeds = run_sweep(cfg, freqs, uncoupled_point).results
    rev = [coupled_point(with_frequency(cfg, f), restart_state(s)) for f, s in reversed(list(zip(freqs, seeds)))]
    assert_same(rev[::-1], a.results)


def test_sweep_on_dask_local_cluster_matches_process_pool():
    import distributed  # the cluster extra is installed by `make setup`: a missing one fails, never skips
    cfg = small()
    freqs = [1650.0, 1750.0]
    with ProcessPoolExecutor(2) as pool:
        ref = coupled_sweep(cfg, freqs, executor=pool)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster, distributed.Client(cluster) as client:
        res = coupled_sweep(cfg, freqs, executor=client.get_executor())
    assert_same(res.results, ref.results)




def test_default_executor_workers_use_one_blas_thread_unless_told_otherwise(monkeypatch):
    import os
    for name in BLAS_THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    with default_executor(1) as pool:
        assert [pool.submit(os.getenv, n).result() for n in BLAS_THREAD_VARIABLES] == ["1"] * 3
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")      # a user's choice is kept
    with default_executor(1) as pool:
        assert pool.submit(os.getenv, "OPENBLAS_NUM_THREADS").result() == "2"


# ---------------------------------------------------------------------------------------------
# Anderson acceleration of the loop (coupling.acceleration = "anderson")

def test_anderson_mixer_converges_where_the_plain_loop_does_not():
    # a fixed point x = G(x) whose error map has spectral radius 1.04 in a 2-D subspace of the
    # (cm, Fs, Fr) vector: the plain loop cannot converge; Anderson(2) is exact after its first two
    # differences span the subspace (measured: error 1.2e-13 at the 4th feedback, 0 restarts)
    from tribodyn.core.coupling import LubricationMixer
    from tribodyn.core.exchange import PairLubrication
    n = 50
    s = np.linspace(0.0, 1.7, n)
    rng = np.random.default_rng(3)
    xs = np.concatenate([50 + 10 * rng.random(n), 5 * rng.random(n) - 2.5, rng.random(n)])
    u, _ = np.linalg.qr(rng.standard_normal((3 * n, 2)))
    M2 = np.array([[1.05, 0.4], [-0.3, 0.92]])
    assert max(abs(np.linalg.eigvals(M2))) > 1.0

    def G(x):
        return xs + u @ (M2 @ (u.T @ (x - xs)))

    def run(acc):
        mixer, x, errs = LubricationMixer(acc, 1.0, 2), None, []
        for _ in range(8):
            g = G(np.zeros(3 * n) if x is None else LubricationMixer._vec(x))
            x = mixer.mix(PairLubrication(s, g[:n], g[n:2 * n], g[2 * n:]), x)
            errs.append(np.abs(LubricationMixer._vec(x) - xs).max())
        return errs, mixer
    plain, _ = run("none")
    acc, mixer = run("anderson")
    assert plain[-1] > 1.0                                 # the plain loop does not converge
    assert acc[-1] < 1e-9 * np.abs(xs).max() and mixer.restarts == 0


def test_anderson_never_feeds_a_negative_mesh_damping():
    # G(x) = 2 x + 1 in every entry: its fixed point is x = -1, which Anderson finds exactly (a linear
    # scalar map); a negative cm is outside the EHL's range, so the mixer takes the plain step instead
    from tribodyn.core.coupling import LubricationMixer
    from tribodyn.core.exchange import PairLubrication
    s = np.linspace(0.0, 1.7, 20)
    lub = lambda v: PairLubrication(s, np.full(20, v), np.full(20, v), np.full(20, v))  # noqa: E731
    mixer = LubricationMixer("anderson", 1.0, 2)
    x = mixer.mix(lub(1.0), None)          # the first feedback: not mixed
    x = mixer.mix(lub(3.0), x)             # G(1) = 3: one history entry, plain
    out = mixer.mix(lub(7.0), x)           # G(3) = 7: the Anderson step would be -1
    assert np.all(out.mesh_damping_ns_per_m == 7.0) and mixer.restarts == 1
    # the same map shifted so that its fixed point is positive: the Anderson step is taken (x = 4)
    mixer = LubricationMixer("anderson", 1.0, 2)
    x = mixer.mix(lub(6.0), None)          # G(x) = 2 x - 4
    x = mixer.mix(lub(8.0), x)
    out = mixer.mix(lub(12.0), x)
    np.testing.assert_allclose(out.mesh_damping_ns_per_m, 4.0, rtol=1e-12)
    assert mixer.restarts == 0


def _auto_run(radius, feedbacks=12):
    """The mixers on x = G(x) = xs + radius * (x - xs) in a 2-D subspace, with the loop's residual
    (relative change of the fed-back vector, standing in for Eq. 12's mesh force)."""
    from tribodyn.core.coupling import LubricationMixer
    from tribodyn.core.exchange import PairLubrication
    n = 40
    s = np.linspace(0.0, 1.7, n)
    rng = np.random.default_rng(5)
    xs = np.concatenate([50 + 10 * rng.random(n), 5 * rng.random(n) - 2.5, rng.random(n)])
    u, _ = np.linalg.qr(rng.standard_normal((3 * n, 2)))
    M2 = radius * np.array([[0.8, 0.6], [-0.6, 0.8]])        # a rotation scaled: spectral radius = radius
    out = {}
    for acc in ("none", "auto"):
        mixer, x, errs, res = LubricationMixer(acc, 1.0, 2), None, [], []
        for _ in range(feedbacks):
            xv = np.zeros(3 * n) if x is None else LubricationMixer._vec(x)
            g = xs + u @ (M2 @ (u.T @ (xv - xs)))
            x = mixer.mix(PairLubrication(s, g[:n], g[n:2 * n], g[2 * n:]), x, res)
            new = LubricationMixer._vec(x)
            res.append(np.abs(new - xv).sum() / np.abs(new).sum())
            errs.append(np.abs(new - xs).max())
        out[acc] = (np.array(errs), mixer)
    return out


def test_auto_acceleration_keeps_the_plain_loop_where_it_contracts_fast():
    # spectral radius 0.1: every feedback cuts the residual ~10x (> 1 / AUTO_SLOW_CONTRACTION), so
    # "auto" feeds back exactly the plain loop's iterates and never mixes
    out = _auto_run(0.1, 8)
    np.testing.assert_array_equal(out["auto"][0], out["none"][0])
    assert out["auto"][1].anderson_from is None and out["auto"][1].first_mixed is None


def test_auto_acceleration_switches_to_anderson_where_the_loop_contracts_slowly():
    # spectral radius 0.9 (as the plain loop near the 500-900 Hz resonances at Rq 0.66 um, 0.5-0.75
    # measured): the plain loop is still at ~0.9^12 of its first error after 12 feedbacks; "auto"
    # switches after the first feedback with a ratio above 0.3 and Anderson(2) is exact on a linear
    # map in a 2-D subspace once two differences span it
    from tribodyn.core.coupling import AUTO_SLOW_CONTRACTION
    assert AUTO_SLOW_CONTRACTION < 0.9
    out = _auto_run(0.9, 12)
    plain, (auto, mixer) = out["none"][0], out["auto"]
    assert plain[-1] > 0.1 * plain[0]
    # the first residual (from x = 0, as the loop's from Fs = Fr = cm = 0) is large, so the first
    # ratio above 0.3 is r3 / r2, known when the fourth feedback is mixed
    assert mixer.anderson_from == 4
    np.testing.assert_array_equal(auto[:3], plain[:3])   # the same loop until then
    assert auto[-1] < 1e-9 * plain[0] and mixer.restarts == 0


def _assert_one_discrete_map(r, key, max_feedbacks):
    log = r.engagement_log
    assert len({e["steps"] for e in log}) == 1 and len({e["grid_points"] for e in log}) == 1, key
    assert all(any("kept" in n for n in e["notes"]) for e in log[1:]), key
    assert log[-1]["warm_steps"] > 0.5 * log[-1]["steps"], key
    assert r.iterations <= max_feedbacks, (key, r.residual_history)


def test_the_loop_iterates_one_discrete_map(points):
    # every feedback after the first keeps the first one's EHL grid and time steps (so the warm starts
    # fit) and converges in few feedbacks: measured 1450 Hz Rq 0.3 3 feedbacks, 929 steps each,
    # warm 0, 376, 750
    _assert_one_discrete_map(points.converged(1450.0, 0.3), (1450.0, 0.3), 4)


@slow
def test_the_loop_iterates_one_discrete_map_near_resonance_at_rq_0p66(points):
    # the same at 1700 Hz Rq 0.66, where the loop contracts by only ~2-10x a feedback: measured 6
    # feedbacks (5.7e-3 4.0e-4 1.4e-4 7.3e-5 1.3e-5 3.2e-6), 1042 of the last engagement's 1044 steps
    # warm. With the contact open width 1 and the fused field kernel alone (same formulas, other
    # round-off) it took 7 (8.9e-3 9.5e-4 2.1e-4 1.2e-4 4.7e-5 1.0e-5 4.1e-6): at this point the EHL
    # map moves by ~1e-4 in Eq. 12's measure with the Newton path (round-off, line search, split
    # steps), so the count is asserted with one feedback of margin
    _assert_one_discrete_map(points.converged(*SLOW_POINT), SLOW_POINT, 7)


def test_anderson_loop_reaches_the_plain_loops_point(solved):
    # smooth 3000 Hz: the plain loop converges in 2 feedbacks; Anderson must end on the same
    # operating point (within the Eq. 12 tolerance; the first feedback is not mixed)
    plain = solved[(3000.0, 0.0)]
    r = solve_coupled(small(3000.0, **{"coupling.acceleration": "anderson"}))
    assert r.converged and r.residual < 1e-5
    # both are within 1e-5 of the fixed point in Eq. 12's measure (as the relaxation test)
    assert mesh_force_residual(r.dynamics.mesh_force_n, plain.dynamics.mesh_force_n) < 3e-5


def test_solve_cli_says_when_a_rough_result_is_not_grid_converged(capsys):
    # the engagement's resolution caveat (ehl.ROUGH_CONVERGED_DX_M) reaches the user of `tribodyn solve`
    # on stderr, naming the grid's dx; one feedback only (not converged: exit 3), the note is the point
    from tribodyn.cli import main as cli_main
    sets = [f"{k}={v}" for k, v in SMALL.items()] + ["coupling.max_iterations=1"]
    rc = cli_main(["solve", "--mesh-frequency", "3000", "--rq", "0.66", "--json"] + [a for s in sets for a in ("--set", s)])
    err = capsys.readouterr().err
    assert rc == 3
    notes = [ln for ln in err.splitlines() if ln.startswith("tribodyn solve: note:")]
    assert len(notes) == 1 and "not grid-converged" in notes[0] and "dx = " in notes[0], err[-2000:]
