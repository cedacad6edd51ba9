"""Transient mixed EHL line contact of one tooth pair (paper §2.2, Eq. 5-10; DESIGN §1, §5).

Public API (the coupling code and the ROS nodes call exactly these):
    solve_engagement(kin, lub, roughness, gear, options, snapshots=0, progress=None, warm_start=None,
                     keep_states=False, discretization=None) -> EngagementResult
    solve_steady_smooth(load_per_width_n_per_m, radius_m, rolling_speed_m_s, slide_roll, lub, gear, options)
        -> SteadyEHLResult
    EngagementResult.to_lubrication(s_grid) -> PairLubrication

Scheme (all SI, x along the rolling direction, inlet at x < 0, ur = (u1 + u2)/2 > 0):
- Grid: uniform, N nodes on -2.5 amax <= x <= 1.5 amax, amax the largest Hertz half-width of the
  engagement; when the surfaces are rough N is raised until dx <= options.max_dx_m (the result
  reports the N used in `grid_points` and says so in `notes`).
- Film (Eq. 6): h = h0(t) + x^2/(2 Req(t)) + V(x, t) - S1(x - X1(t)) - S2(x - X2(t)), X_j = int u_j dt,
  V = K p with K the plane-strain influence coefficients of piecewise-constant pressure cells
  (both bodies, E'), K_ij = -(4 / (pi E')) int_cell_j ln|x_i - s| ds, evaluated by DC-FFT
  (Liu, Wang & Liu 2000; 2N zero padding; kernel FFT computed once per grid).
- Reynolds (Eq. 5a) in flux form, unified with the reduced equation (5b) as in Hu & Zhu (2000):
      d/dx(f dp/dx) - ur d(rho h)/dx - d(rho h)/dt = 0,
  f = rho (h^3 - h_c^3) / (12 eta*) (= rho h^3 cosh(tau_m/tau0) / (12 eta) for h >> h_c),
  eta* = eta / cosh(tau_m/tau0) = eta / sqrt(1 + (eta us / (tau0 h))^2); f vanishes continuously at
  the contact film h_c = CONTACT_FILM_M and is 0 below it (asperity contact nodes): there the same
  discrete equation reduces to ur d(rho h)/dx + d(rho h)/dt = 0 and the pressure follows from the
  elastic coupling h(p). Discretisation: central second differences with arithmetic-mean face
  coefficients (Venner & Lubrecht; see _faces for why not the harmonic mean), first-order upwind wedge, BDF2 squeeze term at
  fixed x (backward Euler at the first step of contact and in split steps). Cavitation (active set): Reynolds / Swift-Stieber condition p >= 0 as a
  complementarity problem (p >= 0, R <= 0, p R = 0); through a cavitated stretch the flow carries
  the mass that left the last full-film node (min with the local gap, never below rho h_c: a
  mass-conserving simplification in the spirit of JFO, core/ehl_kernels.carried_mass), so
  asperities in the outlet and squeeze films are fed consistently.
- Solution of each time step: semi-smooth Newton on (p, h0) with the exact Jacobian of the
  discrete system J = A_p + A_h K (A_p, A_h tridiagonal: d R / d p at fixed h and d R / d h; K the
  dense symmetric Toeplitz influence matrix), bordered by the load balance dx sum p = W_T / b
  (so h0(t) is an unknown of the same system); dense LU (reused across iterations and steps while
  it contracts, chord steps; rows of nodes that changed class are replaced by a Woodbury update),
  backtracking line search on the scaled residual, a step cap of
  MAX_STEP p_H; after FREEZE_AFTER iterations the cavitated set may only grow (no cycling) and at
  convergence it is checked (no held node may want p > TOL_CAV p_H; wrongly held nodes are
  released, and so is a held node whose surfaces interpenetrate, h < 0). Above KRYLOV_NEWTON_MIN_N
  nodes (options.linear_solver "auto") the Newton step is instead solved by right-preconditioned
  GMRES on the exact Jacobian (matrix-free, deflection by FFT; preconditioner: the Jacobian's band
  |i - j| <= 2 by banded LU, the h0 column and load row eliminated exactly; inexact Newton, GMRES
  tolerance 1e-2 x the last step down to 1e-7): O(N log N) an iteration instead of O(N^3), measured
  10x faster per smooth step at N = 1024 (in the coupled solve; see KRYLOV_NEWTON_MIN_N). A step that fails is retried as 2, 4, ... 16 substeps (inputs interpolated), whose end then
  starts Newton on the step's own unsplit BDF2 equations (so a split does not change the step's result).
  Convergence: max |dp| < 1e-7 p_H and load error < 1e-7, else ConvergenceError (time step, residual).
- Cavitation and asperity contact, ehl.complementarity (default "auto": "fischer_burmeister" for
  rough surfaces, "active_set" for smooth ones; the active set is what the bullets above describe):
  "fischer_burmeister" makes every node's fill fraction theta an unknown (mass rho theta max(h, h_c),
  Jakobsson-Floberg-Olsson mass-conserving cavitation) and closes asperity contacts to the contact
  film instead of Hu & Zhu's reduced equation: per node
      phi(min(p / p_H, (h - h_c) / h_c), 1 - theta) = 0,  phi(a, b) = a + b - sqrt(a^2 + b^2),
  i.e. full film (theta = 1), cavitated (p = 0, theta <= 1) or contact (h = h_c, p >= 0, the fluid
  content from the node's own mass balance). A face passes pressure flow in proportion to the
  smoothstep openness of its two nodes (0 at h_c, 1 from 2 h_c: OPEN_WIDTH), so a closed contact passes no
  lubricant; backward-Euler squeeze (BDF2 is not positivity preserving: it produced negative
  masses where a node closes within a step); film and boundary shear blended by the same openness
  in the friction sums. One semismooth Newton system (Woloszynski et al. 2015 solve the JFO
  complementarity the same way; step cap MAX_STEP p_H, backtracking over at most FB_LINE_SEARCH
  trials on the scaled residual, the last trial taken whole), the phi rows of pressure-branch nodes eliminated (n + k + 1
  unknowns, k gap-branch nodes), and in the dense step also the nodes cavitated at p = 0 (their
  columns have no elastic part: _fb_dense; about half the grid in a rough contact, so the LU is
  ~8x cheaper). linear_solver "reuse" (the "auto" choice above KRYLOV_NEWTON_MIN_N nodes): that
  factorisation is kept and preconditions GMRES (matrix-free, deflection by FFT) in the following
  Newton iterations and time steps while the gap-branch nodes stay the same and GMRES converges
  within REUSE_GMRES_MAX iterations (measured: N = 1024, Rq 0.66 um, a 40-step window: 190
  factorisations instead of 489, 99 instead of 147 ms a step). There the factorisation is made in
  single precision (FB_SINGLE_LU) and even its own Newton step is solved by that GMRES on the exact
  system: the solves with it are memory-bound, and half the bytes made 77-136-step windows 11-22 %
  faster at N = 1024, the same solutions to 1e-11; "krylov": the banded-preconditioned GMRES above.
  Small grids ("dense", N <= DENSE_DEFLECTION_MAX_N) run a step's whole Newton iteration in one
  numba kernel (ehl_kernels.fb_newton_dense, FB_NEWTON_KERNEL; _Solver._fb_newton's Python loop is
  the reference). In the trial iterates of a step's first FB_PROJECT_CONTACT_FILL iterations an
  asperity-contact node's fill fraction is held at theta <= 1, and at every iteration every other
  node's too (FB_PROJECT_FILL_BOUND). First guess of a time step:
  the previous state carried with the mean surface travel, its interpenetrating gaps closed
  (_close_gaps); in the Eq. 12 loop first the previous feedback's solution of the same step
  (warm_start, with a Newton budget of at least WARM_MAX_NEWTON iterations). Why the formulation: with the
  active set the discrete rough problem had several solutions (nodes held at p = 0 between
  interpenetrating surfaces, films down to -0.75 um), so the rough EHL map jumped and the Eq. 12
  loop stalled; with this formulation a 1e-9..1e-6 load change moves the outputs in proportion and
  the film never falls below h_c (tests/test_ehl.py, `python -m bench sensitivity`).
- Start of contact: steady solution (speed continuation if needed), then the roughness faded in
  over ROUGH_RAMP pseudo-steps of the rule time step.
- Time step rule: rough surfaces: dt = c dx / max(|u1|, |u2|), c = options.rough_cells_per_step (2 by
  default: the faster roughness moves at most two cells a step; at a fixed grid a finer step creates
  grid-scale asperity contacts, and c = 2 was closer to the fine grids than c = 1 at Rq 0.66 um,
  1450-3000 Hz; along c = 2 rough Fs converges with dx (0.35 -> 0.25 um: < 0.6 %) but is not
  converged at dx 1 um (ROUGH_CONVERGED_DX_M; bench rough_step, refine_dt_rough); smooth: dt = 1 / (150 fm), 263 steps an engagement (only the
  load, radii and speeds change).
  options.steps_per_engagement > 0 overrides both. In the Eq. 12 loop a rough feedback keeps the
  previous feedback's grid and time steps (EngagementDiscretization) while amax and max|u| dt / dx stay
  within DISCRETIZATION_MARGIN, so that the loop iterates one discrete map (a rough engagement thus
  depends on the feedback before it: a restarted ROS EHL node, without it, chooses afresh).
- Roughness placement: the material under x at time t is xi_j = x - x_left + off_j - X_j(t), off_j the
  nominal travel int u_jk dt (+ TRAVEL_MARGIN): the start of contact meets the same material whatever
  the vibration, and a step depends only on the speeds up to it.
- Friction (Eq. 7-10, Eq. 10b read F2 = cm[...] + Fs + Fr), per pair, A = dx * face width; viscous
  sums over film nodes only, boundary shear mu_b p over contact nodes only (Eq. 9 remark);
  the boundary shear carries the sign of the sliding (u2 - u1):
      cm = A sum eta*/h
      Fs = A sum_contact mu_b p sgn(u2k - u1k) + A sum_film tau_c(u2k - u1k)
      Fr = A sum_film (h/2) dp/dx
      F1 = A sum_film [tau_c(u2 - u1) - (h/2) dp/dx] + A sum_contact mu_b p sgn(u2 - u1)
      F2 = A sum_film [tau_c(u2 - u1) + (h/2) dp/dx] + A sum_contact mu_b p sgn(u2 - u1)
  with tau_c(du) = eta* du / h ("paper", Eq. 7-8 as printed) or tau0 asinh(eta du / (tau0 h))
  ("eyring"; DESIGN §1: the printed form caps the Couette stress near tau0). Fs uses the
  kinematic velocities (u1k, u2k) so that F1 = cm [(u2 - u2k) - (u1 - u1k)] + Fs - Fr exactly for
  the "paper" form (to first order for "eyring", whose slope d tau_c / d du is also eta*/h).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.fft as sfft
import scipy.linalg as sla
from scipy.linalg import lapack

from . import ehl_kernels as kern
from . import hertz
from .config import EHLOptions, GearPair, LubricantState, Roughness
from .errors import ConvergenceError, InputError
from .exchange import PairKinematics, PairLubrication
from .lubricant import ROELANDS_LN_ETA_INF
from .roughness import surface_profiles

CONTACT_FILM_M = 5.0e-9          # film below which a node is an asperity contact (reduced Reynolds)
NO_CONTACT_LOAD_FRACTION = 1e-3  # W_T below this fraction of the engagement's peak: teeth apart
SMOOTH_STEPS_PER_PERIOD = 150    # time steps per mesh period of a smooth engagement (rule above)
TOL_DP = 1e-7                    # Newton: max |dp| / p_H
TOL_LOAD = 1e-7                  # Newton: |dx sum p - w| / w
MAX_NEWTON = 100
REFACTOR_ON_SET_CHANGE = True     # a change of the cavitated set forces a new LU (faster overall than chord steps)
TOL_CAV = 1e-4                   # complementarity: a held node may want at most 1e-4 p_H
MAX_RELEASES = 6                 # rounds of releasing wrongly held nodes before giving up
WOODBURY = True                  # node-class changes update the reused LU (rank-k) instead of refactorising
CHORD_RATE = 0.5                 # a reused LU is refreshed when a chord step contracts less than this
WOODBURY_MAX = 24                # more changed rows than this: refactorise
LINE_SEARCH = 4                  # step halvings tried when the residual norm does not fall
FB_LINE_SEARCH = 8               # ... Fischer-Burmeister (measured, reduced grid, Rq 0.66 um: 4 trials 38.8, 6 or 8 24.8 Newton iterations a step)
FB_NONMONOTONE = 8               # ... a trial accepted against the largest of the last 8 merits (measured, reduced grid, 3000 Hz, one engagement: Rq 0.3 19.4 -> 14.5 s, Rq 0.66 25.5 -> 21.9 s, same solution; M = 3, 12, 20 less; N = 1024 window 181 -> 177 ms a step)
BDF2 = True                      # second-order squeeze term (backward Euler at the first step and in substeps)
POLISH_SPLITS = True             # after a split, solve the unsplit step from the substeps' end (advance)
MAX_SPLIT = 4                    # a failed time step is retried as 2, 4, ..., 2**MAX_SPLIT substeps
FREEZE_AFTER = 12                # Newton iterations after which the node classes are frozen
MAX_NEWTON_START = 400           # the steady start moves the cavitation boundary about a node an iteration
KRYLOV_NEWTON_MIN_N = 300         # linear_solver "auto": above this many nodes "reuse" (Fischer-Burmeister), "krylov" (active set)
# Active set (smooth films) above KRYLOV_NEWTON_MIN_N: banded Krylov, not the reused dense LU. Measured,
# session 16: on ehl.example_kinematics (3000 Hz, one engagement) dense was faster (N = 1024 11.2 against
# 23.8 s; 2048: 152 against 310 s), but in the coupled solve it is slower (`tribodyn solve --set
# ehl.linear_solver=...`, idle machine: 3000 Hz 36.5 against 12.5 s, 1700 Hz 16.8 against 10.4 s; the
# report's smooth sweep 567 against 422 s), so "auto" stays Krylov there
KRYLOV_BAND = 2                  # preconditioner half-bandwidth (measured: 25 GMRES its at q = 2..64 alike)
KRYLOV_NEWTON_RTOL = 1e-7        # GMRES relative residual of a Newton step near convergence ...
KRYLOV_NEWTON_RTOL_MAX = 1e-2    # ... and while the steps are large (1e-2 x the last step, in p_H)
KRYLOV_NEWTON_MAX = 80           # GMRES iterations (x KRYLOV_RESTARTS) before falling back to dense LU
KRYLOV_RESTARTS = 3
REUSE_GMRES_MAX = 20             # linear_solver "reuse": GMRES iterations on a reused factorisation before a fresh LU
REUSE_REFRESH_ITS = 10           # ... and iterations above which it is refreshed at the next Newton step
DEBUG = False                    # print the Newton iterations (development aid)
MAX_STEP = 2.0
DENSE_DEFLECTION_MAX_N = 256     # deflection by the dense Toeplitz product up to this N, by FFT above
# Fischer-Burmeister: a face passes pressure flow in proportion to the openness of its nodes, 0 at
# h_c, 1 from (1 + OPEN_WIDTH) h_c (smoothstep; measured: a band of 0.1 h_c made Newton split 36 of
# 40 steps of a rough window and fail on another). The friction sums blend boundary and film shear
# over a narrower band, FRICTION_BLEND_WIDTH h_c, close to the paper's split at h_c (measured: a
# blend over h_c..2 h_c raised the 1700 Hz Rq 0.3 Fbx rms to 1783 N)
OPEN_WIDTH = 1.0
FRICTION_BLEND_WIDTH = 0.1
FB_MAX_NEWTON = 200              # Fischer-Burmeister: Newton iterations a step
FB_GAP_SCALE = 1.0               # Fischer-Burmeister: the gap branch measures h - h_c in units of this many h_c
FB_SINGLE_LU = True              # Fischer-Burmeister, "reuse": factorisations in single precision, GMRES on the exact system (_fb_dense)
FB_NEWTON_KERNEL = True          # Fischer-Burmeister, dense LU, N <= DENSE_DEFLECTION_MAX_N: the Newton iteration in one kernel
# A node near an asperity contact (gap branch) carries the mass rho theta h_c, 100-300x less than its
# neighbours', so the Newton step asks its fill fraction for jumps of 10-1e4 (past theta <= 1, the FB
# row's kink, which the linearisation does not see) and the cap cuts the whole step to a few %. For
# the first FB_PROJECT_CONTACT_FILL iterations of a step the trial iterates keep such a node's theta
# at or below max(1, theta) (a projection onto the bound; the equations and roots are unchanged);
# after that the plain iteration (unlimited, a state of step 20 of the tests' rough window cycled for
# 200 iterations). Measured, reduced grid (128 nodes), all Newton iterations of a coupled point,
# without / with: 3000 Hz Rq 0.66 38484 / 33314, 1700 Hz Rq 0.3 59985 / 47064, 800 Hz Rq 0.66
# 192551 / 151500 (7 / 6 feedbacks); limits 15 and 60 within 5 % of 30; N = 1024 windows (s = 0.95,
# 0.15; unlimited): 627 / 536, 1090 / 1006.
FB_PROJECT_CONTACT_FILL = 30
# The same bound for the other nodes, at every iteration: a trial iterate keeps a pressure-branch
# node's theta <= 1. The full Newton step from the predicted start pushes a few nodes at the
# cavitation boundary past theta = 1 (the FB kink), the merit rises there and the line search halves
# the whole step (at N = 1024 the first 3-4 iterations of a step are cut to 1/4-1/2). Measured, the
# same solutions to 10 digits: reduced grid, 3000 Hz Rq 0.66 coupled point (Python path) 32157 ->
# 29077 Newton iterations; N = 1024 pitch window (48 steps) 9.88 -> 9.54 a step, 301 -> 252
# factorisations. Clipping p >= 0 as well was worse (reduced point: 69107, 38 split steps).
FB_PROJECT_FILL_BOUND = True
FB_PREDICT = True                # Fischer-Burmeister: close the moved roughness's gaps before Newton (_close_gaps)
FB_ELIMINATE_B1 = 1e-12          # Fischer-Burmeister, dense step: a node whose column is scaled by b1 below this is eliminated
DISCRETIZATION_MARGIN = 0.1      # a later Eq. 12 feedback keeps the grid and time steps while amax and max|u| stay within 10 %
TRAVEL_MARGIN = 0.02             # roughness anchored with the nominal surface travel + 2 % (the vibratory part is ~1e-3 of it)
WARM_LOAD_CHANGE = 2e-3          # a step warm-starts only if its load moved less than this since that feedback
WARM_MAX_NEWTON = 12             # Newton iterations allowed from a warm-start guess before the usual start (a cold step takes ~10)
# ... or the mean Newton iterations of this engagement's cold steps so far, if more, up to this many:
# a reduced grid's cold steps take 20-33 (a warm try that fails there costs less than a cold step).
# Measured, reduced grid, all Newton iterations of a coupled point, budget 12 / this rule: 600 Hz
# Rq 0.66 283138 / 237821 (fixed 20: 247050, 30: 236789), 800 Hz Rq 0.66 215506 / 174087, 1700 Hz
# Rq 0.3 53681 / 52414. At N = 1024 cold steps take ~11: the budget stays 12.
WARM_MAX_NEWTON_CAP = 40
ROUGH_RAMP = 10                  # pseudo-steps fading the roughness in at the start of contact
# Above this dx rough Fs and the asperity load fraction may not be grid-converged (bench rough_step,
# Rq 0.66 um, 1450 and 2150 Hz, against dx 0.25 um at 2 cells a step, where dx 0.35 -> 0.25 um moves Fs
# < 0.6 % and cm < 0.1 %: at dx 1 um Fs 1.7-7.4x with the default 2 cells a step, 6-35x with 1; at
# 0.5 um within 13 %; cm within 3.4 %; Rq 0.3 um at dx 1 um Fs within 4 %, cm 2 %, bench
# refine_dt_rough; yet the 1700 Hz 90 C coupled points' Fbx rms falls 25 % (Rq 0.3) and 11 % (Rq 0.66) from dx 0.88 to
# 0.5 um, the coarse grid's Fs spikes gone): a rough engagement on a coarser grid says so in its notes
ROUGH_CONVERGED_DX_M = 0.5e-6
ROUGH_RESOLUTION_MARK = "not grid-converged"   # in that note: what callers (tribodyn solve) look for


# ----------------------------------------------------------------------------------------------
# grid and elastic deflection

class Grid:
    """Uniform grid on [-2.5 a, 1.5 a] and its influence coefficients (DC-FFT)."""

    def __init__(self, amax_m: float, n: int, e_prime_pa: float):
        self.n = int(n)
        self.amax = float(amax_m)
        self.x = np.linspace(-2.5 * amax_m, 1.5 * amax_m, self.n)
        self.dx = float(self.x[1] - self.x[0])
        self.e_prime = float(e_prime_pa)
        d = np.arange(self.n) * self.dx
        self.kern = _influence(d, self.dx, e_prime_pa)          # K[|i - j|]
        # circulant embedding of the Toeplitz K in a fast FFT length >= 2N - 1 (2N itself can be slow)
        self.nfft = sfft.next_fast_len(2 * self.n - 1, real=True)
        circ = np.zeros(self.nfft)
        circ[: self.n] = self.kern
        circ[self.nfft - self.n + 1:] = self.kern[:0:-1]
        self.kf = sfft.rfft(circ)
        self._dense = None

    def deflect(self, p: np.ndarray) -> np.ndarray:
        if self.n <= DENSE_DEFLECTION_MAX_N:      # small grids: the matrix product beats the FFT's call overhead
            return self.dense @ p
        return sfft.irfft(sfft.rfft(p, self.nfft) * self.kf, self.nfft)[: self.n]

    @property
    def dense(self) -> np.ndarray:
        if self._dense is None:
            self._dense = sla.toeplitz(self.kern)
        return self._dense


def _influence(d: np.ndarray, dx: float, e_prime: float) -> np.ndarray:
    def F(u):
        au = np.abs(u)
        return np.where(au > 0, u * np.log(np.where(au > 0, au, 1.0)) - u, 0.0)
    return -(4.0 / (math.pi * e_prime)) * (F(d + 0.5 * dx) - F(d - 0.5 * dx))


# ----------------------------------------------------------------------------------------------
# lubricant fields

@dataclass
class _Lub:
    eta0: float
    ln_term: float
    z: float
    p0: float
    rho0: float
    tau0: float
    mu_b: float

    @staticmethod
    def of(lub: LubricantState) -> "_Lub":
        ln_term = math.log(lub.eta0_pa_s) + ROELANDS_LN_ETA_INF
        return _Lub(lub.eta0_pa_s, ln_term, lub.alpha_per_pa * lub.roelands_p0_pa / ln_term, lub.roelands_p0_pa,
                    lub.rho0_kg_m3, lub.eyring_stress_pa, lub.boundary_friction)

    def eta(self, p):
        q = 1.0 + np.maximum(p, 0.0) / self.p0
        qz = q**self.z
        eta = self.eta0 * np.exp(self.ln_term * (qz - 1.0))
        dln = self.ln_term * self.z * qz / q / self.p0
        return eta, dln

    def rho(self, p):
        pp = np.maximum(p, 0.0)
        den = 5.9e8 + pp
        return self.rho0 * (5.9e8 + 1.34 * pp) / den, self.rho0 * 0.34 * 5.9e8 / den**2


@dataclass
class _Step:
    """Inputs of one time step."""
    w: float          # load per unit width [N/m]
    req: float
    u1: float
    u2: float
    rough: np.ndarray  # S1 + S2 on the grid at this time
    inv_dt: float     # 0: steady
    m_old: np.ndarray | None  # (rho h) at the previous time, same x

    @property
    def ur(self):
        return 0.5 * (self.u1 + self.u2)

    @property
    def us(self):
        return self.u1 - self.u2


class _Fields:
    __slots__ = ("h", "rho", "drho", "eta", "dlneta", "etas", "f", "fh", "fp", "contact", "m", "carry", "cav", "theta", "open", "dopen")


def _film(p, h0, st: _Step, grid: Grid) -> np.ndarray:
    """Film thickness (Eq. 6): h0 + x^2 / 2R + elastic deflection - roughness S1 + S2."""
    x = grid.x
    return h0 + x * x / (2.0 * st.req) + grid.deflect(p) - st.rough


def _fields(p, h0, st: _Step, grid: Grid, lb: _Lub, cav: np.ndarray | None, theta: np.ndarray | None = None) -> _Fields:
    """Film, lubricant properties, flow coefficient and their derivatives for pressure p; cav is the
    cavitated set used for the mass carried through cavitation (active set), or theta the fill
    fraction of every node (complementarity "fischer_burmeister": mass rho theta h)."""
    F = _Fields()
    h = _film(p, h0, st, grid)
    # lubricant properties at p >= 0 (lb clips); a Fischer-Burmeister iterate may be slightly negative,
    # where they do not depend on p
    rho, drho = lb.rho(p)
    eta, dlneta = lb.eta(p)
    neg = p < 0.0
    if neg.any():
        drho = np.where(neg, 0.0, drho)
        dlneta = np.where(neg, 0.0, dlneta)
    contact = h <= CONTACT_FILM_M
    hp = np.maximum(h, CONTACT_FILM_M)
    s = eta * abs(st.us) / (lb.tau0 * hp)
    s2 = s * s
    sq = np.sqrt(1.0 + s2)
    etas = eta / sq
    # unified Reynolds: the pressure flow vanishes continuously at the contact film,
    # f = rho (h^3 - h_c^3) / (12 eta*) (reduced equation where h <= h_c)
    h3 = hp**3 - CONTACT_FILM_M**3
    c0 = rho / (12.0 * etas)
    f = c0 * h3
    F.h, F.rho, F.drho, F.eta, F.dlneta, F.etas, F.contact = h, rho, drho, eta, dlneta, etas, contact
    F.f = f
    F.fh = np.where(contact, 0.0, c0 * (3.0 * hp * hp - h3 * s2 / ((1.0 + s2) * hp)))
    F.fp = f * (drho / rho - dlneta / (1.0 + s2))
    F.theta = theta
    F.open = F.dopen = None
    if theta is None:
        F.m = rho * h
        F.cav = cav
        F.carry = kern.carried_mass(F.m, rho * CONTACT_FILM_M, cav)
    else:
        # JFO: the node holds rho theta h and passes it on; below the contact film the gap is h_c
        # (an asperity contact holds rho theta h_c; its pressure comes from h = h_c, see solve_fb)
        F.m = rho * theta * hp
        F.carry = F.m
        F.cav = np.zeros(p.shape[0], dtype=bool)
        # openness of the gap: 0 at the contact film, 1 from (1 + OPEN_WIDTH) h_c on (smoothstep); a
        # face conducts pressure flow in proportion to the openness of both its nodes, so that a closed
        # asperity contact does not pass lubricant through itself (the arithmetic face mean alone would)
        F.open, F.dopen = _smoothstep(h, OPEN_WIDTH * CONTACT_FILM_M)
    return F


def _transport(a, nodes: float):
    """a carried downstream by `nodes` grid nodes (linear interpolation; the inlet end value held)."""
    if nodes == 0.0:
        return a.copy()
    i = np.arange(a.shape[0], dtype=float)
    return np.interp(i - nodes, i, a)


def _smoothstep(h, width):
    """0 at the contact film h_c, 1 from h_c + width on (3 t^2 - 2 t^3), and its derivative in h."""
    t = np.clip((h - CONTACT_FILM_M) / width, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) / width


def _faces(f, op=None):
    """East and west face flow coefficients: the arithmetic mean (f_i + f_(i+1)) / 2 (Venner &
    Lubrecht). Why not the harmonic mean 2 f_i f_(i+1) / (f_i + f_(i+1)) (no pressure flow next to a
    closed gap): it makes a node's outflow ~ f_i(p_i) (p_(i+1) - p_i), which has a maximum at
    p_i - p_(i+1) = 1/alpha; past it the discrete problem has no nearby solution (measured: Newton
    stalled at the outlet of the 30 C engagement, step 134, where f falls 430x within one cell)."""
    a, b, c = f[:-2], f[1:-1], f[2:]
    if op is None:
        return 0.5 * (b + c), 0.5 * (a + b)
    return 0.5 * (b + c) * op[1:-1] * op[2:], 0.5 * (a + b) * op[:-2] * op[1:-1]


# d fe / d f_i, d fe / d f_(i+1), d fw / d f_(i-1), d fw / d f_i of the arithmetic mean
FACE_WEIGHTS = (0.5, 0.5, 0.5, 0.5)


def _residual(p, F: _Fields, st: _Step, dx: float) -> np.ndarray:
    f, m, carry = F.f, F.m, F.carry
    fe, fw = _faces(f, F.open)
    R = np.empty_like(p)
    R[0] = p[0]
    R[-1] = p[-1]
    R[1:-1] = (fe * (p[2:] - p[1:-1]) - fw * (p[1:-1] - p[:-2])) / dx**2 - st.ur * (m[1:-1] - carry[:-2]) / dx
    if st.inv_dt:
        R[1:-1] -= (m[1:-1] - st.m_old[1:-1]) * st.inv_dt
    return R


def _bands(p, F: _Fields, st: _Step, dx: float, fixed: np.ndarray):
    """Tridiagonal A_p (d R / d p at fixed h) and A_h (d R / d h) as (sub, diag, sup) rows.
    The carried mass through a cavitated stretch is taken as constant (approximate Newton there)."""
    n = p.shape[0]
    f, fh, fp, rho, drho, h = F.f, F.fh, F.fp, F.rho, F.drho, F.h
    ur, idt = st.ur, st.inv_dt
    dx2 = dx * dx
    ap = np.zeros((3, n))
    ah = np.zeros((3, n))
    i = slice(1, n - 1)
    dpe = (p[2:] - p[1:-1]) / dx2
    dpw = (p[1:-1] - p[:-2]) / dx2
    fe, fw = _faces(f, F.open)
    we_i, we_e, ww_w, ww_i = FACE_WEIGHTS
    if F.open is not None:
        op, dop = F.open, F.dopen
        we_i = we_e = 0.5 * op[1:-1] * op[2:]
        ww_w = ww_i = 0.5 * op[:-2] * op[1:-1]
    c = ur / dx + idt
    if F.theta is None:
        up = np.where(F.cav[:-2] | (h[:-2] < CONTACT_FILM_M), 0.0, ur / dx)   # upwind neighbour in full film
        # node 0 (a boundary, always "held") carries its full film m_0 = rho_0 h_0 (carried_mass)
        up[0] = 0.0 if h[0] < CONTACT_FILM_M else ur / dx
    else:
        up = np.full(n - 2, ur / dx)      # JFO: every node carries its own mass rho theta h
    # mass m = rho h (active set) or rho theta max(h, h_c) (JFO): d m / d p = (m / rho) d rho / d p
    th = np.ones(n) if F.theta is None else F.theta * (h > CONTACT_FILM_M)
    mr = F.m / rho
    ap[0, i] = fw / dx2 - ww_w * fp[:-2] * dpw + up * mr[:-2] * drho[:-2]
    ap[1, i] = -(fe + fw) / dx2 + fp[1:-1] * (we_i * dpe - ww_i * dpw) - c * mr[1:-1] * drho[1:-1]
    ap[2, i] = fe / dx2 + we_e * fp[2:] * dpe
    ah[0, i] = -ww_w * fh[:-2] * dpw + up * rho[:-2] * th[:-2]
    ah[1, i] = fh[1:-1] * (we_i * dpe - ww_i * dpw) - c * rho[1:-1] * th[1:-1]
    ah[2, i] = we_e * fh[2:] * dpe
    if F.open is not None:       # the faces' openness factors depend on the gaps of their nodes
        se, sw = 0.5 * (f[1:-1] + f[2:]), 0.5 * (f[:-2] + f[1:-1])
        ah[0, i] -= sw * dop[:-2] * op[1:-1] * dpw
        ah[1, i] += se * dop[1:-1] * op[2:] * dpe - sw * op[:-2] * dop[1:-1] * dpw
        ah[2, i] += se * op[1:-1] * dop[2:] * dpe
    ap[:, fixed] = 0.0
    ah[:, fixed] = 0.0
    ap[1, fixed] = 1.0
    return ap, ah


def _theta_bands(F: _Fields, st: _Step, dx: float):
    """d R_i / d theta_(i-1) and d R_i / d theta_i of the Reynolds rows (fill fractions, JFO)."""
    n = F.h.shape[0]
    c = st.ur / dx + st.inv_dt
    sub = np.zeros(n)
    diag = np.zeros(n)
    up = st.ur / dx
    hm = np.maximum(F.h, CONTACT_FILM_M)
    sub[1:-1] = up * F.rho[:-2] * hm[:-2]
    diag[1:-1] = -c * F.rho[1:-1] * hm[1:-1]
    return sub, diag


def _theta_apply(tsub, tdiag, dth):
    """The fill-fraction part of the Reynolds rows' product: A_theta dtheta (see _theta_bands)."""
    y = tdiag * dth
    y[1:] += tsub[1:] * dth[:-1]
    return y


def _fischer_burmeister(p, theta, p_scale):
    """phi(a, b) = a + b - sqrt(a^2 + b^2) with a = p / p_scale, b = 1 - theta (zero exactly when a >= 0,
    b >= 0, a b = 0: full film, or cavitated at p = 0 with a partly filled gap) and its partial
    derivatives (d phi / d a, d phi / d b), with the usual choice 1 - 1/sqrt(2) at a = b = 0."""
    a = p / p_scale
    b = 1.0 - theta
    r = np.hypot(a, b)
    deg = r == 0.0
    rr = np.where(deg, 1.0, r)
    da = np.where(deg, 1.0 - math.sqrt(0.5), 1.0 - a / rr)
    db = np.where(deg, 1.0 - math.sqrt(0.5), 1.0 - b / rr)
    return a + b - r, da, db


def _diag(p, F: _Fields, st: _Step, dx: float, k0: float) -> np.ndarray:
    """Diagonal of d R / d p (with the self-influence K0 of the deflection), negative."""
    f = F.f
    d = np.full(p.shape[0], -1.0)
    fe, fw = _faces(f, F.open)
    c = st.ur / dx + st.inv_dt
    d[1:-1] = -(fe + fw) / dx**2 - c * (F.rho[1:-1] * k0 + F.h[1:-1] * F.drho[1:-1])
    return np.minimum(d, -1e-300)


def _jacobian(ap, ah, grid: Grid, w: float, p_scale: float, h_scale: float) -> np.ndarray:
    """Dense bordered Jacobian in scaled unknowns (dp / p_scale, dh0 / h_scale), rows not scaled."""
    n = grid.n
    K = grid.dense
    J = np.empty((n + 1, n + 1))
    Jp = J[:n, :n]
    np.multiply(ah[1][:, None], K, out=Jp)
    Jp[1:, :] += ah[0][1:, None] * K[:-1, :]
    Jp[:-1, :] += ah[2][:-1, None] * K[1:, :]
    idx = np.arange(n)
    Jp[idx, idx] += ap[1]
    Jp[idx[1:], idx[:-1]] += ap[0][1:]
    Jp[idx[:-1], idx[1:]] += ap[2][:-1]
    Jp *= p_scale
    J[:n, n] = (ah[0] + ah[1] + ah[2]) * h_scale
    J[n, :n] = grid.dx / w * p_scale
    J[n, n] = 0.0
    return J


def _jacobian_matvec(ap, ah, grid: Grid, w: float, p_scale: float, h_scale: float, row_scale):
    """v -> row_scale * J v for the bordered Jacobian in scaled unknowns (dp / p_scale, dh0 / h_scale),
    matrix-free: J = [[A_p + A_h K, A_h 1], [dx / w, 0]], K applied by FFT."""
    n, dx = grid.n, grid.dx

    def mv(v):
        dp = v[:n] * p_scale
        dh = grid.deflect(dp) + v[n] * h_scale
        y = np.empty(n + 1)
        y[:n] = kern.band_apply(ap, dp) + kern.band_apply(ah, dh)
        y[n] = dx / w * dp.sum()
        return y * row_scale
    return mv


def _gmres(mv, psolve, b, rtol, maxit, restarts):
    """Right-preconditioned restarted GMRES (classical Gram-Schmidt twice, Givens rotations): solves
    A x = b with A = mv, preconditioner inverse psolve, to |b - A x| <= rtol |b| (the true residual,
    checked at each restart). Returns (x, iterations, converged)."""
    nb = np.linalg.norm(b)
    x = np.zeros_like(b)
    if nb == 0.0:
        return x, 0, True
    total = 0
    r = b
    for _ in range(restarts):
        beta = np.linalg.norm(r)
        if beta <= rtol * nb:
            return x, total, True
        V = np.empty((maxit + 1, b.shape[0]))
        Z = np.empty((maxit, b.shape[0]))
        H = np.zeros((maxit + 1, maxit))
        cs, sn = np.zeros(maxit), np.zeros(maxit)
        gg = np.zeros(maxit + 1)
        gg[0] = beta
        V[0] = r / beta
        k_used = 0
        for k in range(maxit):
            Z[k] = psolve(V[k])
            w = mv(Z[k])
            h = V[: k + 1] @ w
            w = w - h @ V[: k + 1]
            h2 = V[: k + 1] @ w
            w = w - h2 @ V[: k + 1]
            h = h + h2
            hn = np.linalg.norm(w)
            col = np.concatenate([h, [hn]])
            for i in range(k):
                a, c = col[i], col[i + 1]
                col[i], col[i + 1] = cs[i] * a + sn[i] * c, -sn[i] * a + cs[i] * c
            den = math.hypot(col[k], col[k + 1])
            cs[k], sn[k] = (col[k] / den, col[k + 1] / den) if den > 0 else (1.0, 0.0)
            col[k], col[k + 1] = den, 0.0
            gg[k + 1] = -sn[k] * gg[k]
            gg[k] = cs[k] * gg[k]
            H[: k + 2, k] = col
            k_used = k + 1
            total += 1
            if abs(gg[k + 1]) <= 0.5 * rtol * nb or hn == 0.0:
                break
            V[k + 1] = w / hn
        y = sla.solve_triangular(H[:k_used, :k_used], gg[:k_used], check_finite=False)
        x = x + y @ Z[:k_used]
        r = b - mv(x)
        total += 1
    ok = np.linalg.norm(r) <= rtol * nb and bool(np.all(np.isfinite(x)))
    return x, total, ok


@dataclass(frozen=True)
class _FBFactor:
    """A dense factorisation of _fb_step's system (row scales rs) with the cavitated nodes S eliminated
    (_Solver._fb_dense): the runs' bidiagonal L (sdiag, ssub), their rows J_S after elimination, and the
    LU of the remaining rows and columns."""
    n: int
    G: np.ndarray
    S: np.ndarray
    keep: np.ndarray
    rows: np.ndarray
    sdiag: np.ndarray
    ssub: np.ndarray
    JS: np.ndarray
    lu: tuple
    rs: np.ndarray

    def solve(self, r):
        """x with J x = r (J the scaled system factorised; in single precision when the LU is)."""
        b = np.array(r, dtype=float)
        if self.S.size:
            kern.eliminate_runs(_NO_COLUMNS, b, self.S, self.sdiag, self.ssub)
        lu, piv = self.lu
        if lu.dtype == np.float32:
            x, _ = lapack.sgetrs(lu, piv, b[self.rows].astype(np.float32))
        else:
            x, _ = lapack.dgetrs(lu, piv, b[self.rows])
        if not self.S.size:
            return x.astype(float)
        d = np.empty_like(b)
        d[self.keep] = x[:self.keep.size]
        d[self.n:] = x[self.keep.size:]
        d[self.S] = b[self.S] - self.JS @ x
        return d


_NO_COLUMNS = np.zeros((0, 0))


class _Solver:
    """Newton / chord iteration for one time step with a reusable LU factorisation.

    Cavitation: semi-smooth Newton on min(p, -R/|J_ii|) (a node is held at p = 0 when its local
    Newton update would go negative). After FREEZE_AFTER iterations the cavitated set may only grow
    (free nodes driven negative join it), which rules out cycling between sets."""

    def __init__(self, grid: Grid, lb: _Lub, p_scale: float, h_scale: float, linear_solver: str = "auto",
                 complementarity: str = "active_set"):
        self.grid, self.lb = grid, lb
        self.complementarity = complementarity
        self.n_warm_fail = 0             # warm-start guesses from which Newton did not converge
        self.cold_iterations = 0         # Newton iterations of the steps solved without a warm start ...
        self.cold_steps = 0              # ... and their number (the warm-start budget, _warm_budget)
        self.warm_used = False
        if linear_solver == "auto":
            # Fischer-Burmeister: the reused factorisation (measured, N = 1024, Rq 0.66 um, 40-step window:
            # dense 147, reuse 99 ms a step, banded Krylov fails in most Newton steps; N = 746,
            # Rq 0.3 um: dense 192, Krylov 103, reuse 95 ms); active set: banded Krylov (see KRYLOV_NEWTON_MIN_N)
            big = grid.n > KRYLOV_NEWTON_MIN_N
            fb = complementarity == "fischer_burmeister"
            linear_solver = ("reuse" if fb else "krylov") if big else "dense"
        self.krylov_newton = linear_solver == "krylov"
        # "reuse" (Fischer-Burmeister): the last dense factorisation preconditions GMRES (_fb_reuse)
        self.lu_reuse = linear_solver == "reuse"
        self.fb_factor = None
        self.n_gmres = 0
        self.last_step = 1.0
        self.n_fallback = 0
        self.p_scale, self.h_scale = p_scale, h_scale
        self.lu = None
        self.n_single_fail = 0           # single-precision factorisations whose GMRES did not converge (_fb_dense)
        self.n_predict_retry = 0 # Fischer-Burmeister steps solved from the plain start after the predicted one failed
        self.row_scale = None
        self.fixed = None
        self.n_factor = 0
        self.n_iter = 0
        self.n_fft = 0

    def _factor(self, p, F, st, fixed):
        ap, ah = _bands(p, F, st, self.grid.dx, fixed)
        n = self.grid.n
        J = np.empty((n + 1, n + 1))
        rs = kern.bordered_jacobian(ap, ah, self.grid.kern, self.grid.dx / st.w, self.p_scale, self.h_scale, J)
        self.lu = sla.lu_factor(J, overwrite_a=not WOODBURY, check_finite=False)
        self.J0 = J if WOODBURY else None
        self.wood = None
        self.row_scale = rs
        self.fixed = fixed.copy()
        self.n_factor += 1

    def _lin_solve(self, p, F, st, fixed, res):
        """Solve with the reused LU. Rows whose node class changed since the factorisation (cavitated
        <-> free) are replaced exactly by a Sherman-Morrison-Woodbury update (rank = number of
        changed rows); None when too many rows changed (the caller refactorises)."""
        if np.array_equal(fixed, self.fixed):
            return sla.lu_solve(self.lu, res * self.row_scale, check_finite=False)
        if not WOODBURY:
            return None
        changed = np.nonzero(fixed != self.fixed)[0]
        if changed.shape[0] > WOODBURY_MAX:
            return None
        key = changed.tobytes()
        if self.wood is None or self.wood[0] != key:
            grid, n = self.grid, self.grid.n
            K = grid.dense
            ap, ah = _bands(p, F, st, grid.dx, fixed)
            k = changed.shape[0]
            rows = np.zeros((k, n + 1))
            rs = self.row_scale.copy()
            for r, i in enumerate(changed):
                if fixed[i]:
                    rows[r, i] = self.p_scale
                else:
                    row = ah[1, i] * K[i]
                    if i > 0:
                        row = row + ah[0, i] * K[i - 1]
                        row[i - 1] += ap[0, i]
                    if i < n - 1:
                        row = row + ah[2, i] * K[i + 1]
                        row[i + 1] += ap[2, i]
                    row[i] += ap[1, i]
                    rows[r, :n] = row * self.p_scale
                    rows[r, n] = (ah[0, i] + ah[1, i] + ah[2, i]) * self.h_scale
                rs[i] = 1.0 / max(np.abs(rows[r]).max(), 1e-300)
                rows[r] *= rs[i]
            V = rows - self.J0[changed]
            U = np.zeros((n + 1, k))
            U[changed, np.arange(k)] = 1.0
            Z = sla.lu_solve(self.lu, U, check_finite=False)
            C = np.eye(k) + V @ Z
            self.wood = (key, V, Z, sla.lu_factor(C, check_finite=False), rs)
        _, V, Z, Clu, rs = self.wood
        y = sla.lu_solve(self.lu, res * rs, check_finite=False)
        return y - Z @ sla.lu_solve(Clu, V @ y, check_finite=False)

    def _krylov_step(self, p, F, st, fixed, res):
        """Newton step by right-preconditioned GMRES on the exact Jacobian (matrix-free: the deflection
        by FFT), preconditioned by its near-diagonal band (|i - j| <= KRYLOV_BAND, banded LU) with the
        h0 column and the load row eliminated exactly (Schur complement). O(N log N) a GMRES iteration
        instead of the dense LU's O(N^3). Sets self.row_scale; None if GMRES does not converge."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs, q = self.p_scale, self.h_scale, KRYLOV_BAND
        ap, ah = _bands(p, F, st, dx, fixed)
        ab = np.zeros((3 * q + 1, n))
        col = np.empty(n)
        rs = np.empty(n + 1)
        kern.banded_jacobian(ap, ah, grid.kern, q, ps, hs, ab, col, rs)
        rs[n] = st.w / (dx * ps)              # load row scaled to all ones
        lu, piv, info = lapack.dgbtrf(ab, q, q, overwrite_ab=True)
        if info != 0:
            return None
        g, _ = lapack.dgbtrs(lu, q, q, col, piv)
        lg = g.sum()
        if lg == 0.0 or not np.isfinite(lg):
            return None
        self.row_scale = rs
        self.n_factor += 1

        def psolve(r):
            y, _ = lapack.dgbtrs(lu, q, q, r[:n], piv)
            z = (y.sum() - r[n]) / lg
            return np.concatenate([y - g * z, [z]])

        mv = _jacobian_matvec(ap, ah, grid, st.w, ps, hs, rs)
        # inexact Newton: a loose linear solve while the Newton steps are large, tight near convergence
        rtol = min(KRYLOV_NEWTON_RTOL_MAX, max(KRYLOV_NEWTON_RTOL, 1e-2 * self.last_step))
        d, its, ok = _gmres(mv, psolve, res * rs, rtol, KRYLOV_NEWTON_MAX, KRYLOV_RESTARTS)
        self.n_gmres += its
        self.n_fft += its
        return d if ok else None

    def _fb_system(self, p, h0, theta, st: _Step):
        """Fields and rows of the Fischer-Burmeister system (see solve_fb) at (p, h0, theta), by one
        kernel (ehl_kernels.fb_fields; _fb_system_reference is the same by _fields, _residual and
        _fischer_burmeister)."""
        grid, lb = self.grid, self.lb
        h = _film(p, h0, st, grid)
        self.n_fft += 1
        m_old = st.m_old if st.inv_dt else h
        (rho, drho, eta, dlneta, etas, f, fh, fp, contact, m, op, dop, resid, da, db, gap) = kern.fb_fields(
            p, h, theta, m_old, float(st.inv_dt), st.ur, st.us, grid.dx, st.w, self.p_scale, CONTACT_FILM_M,
            FB_GAP_SCALE, OPEN_WIDTH, lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0, lb.tau0)
        F = _Fields()
        F.h, F.rho, F.drho, F.eta, F.dlneta, F.etas, F.contact = h, rho, drho, eta, dlneta, etas, contact
        F.f, F.fh, F.fp, F.m, F.carry, F.theta, F.open, F.dopen = f, fh, fp, m, m, theta, op, dop
        F.cav = np.zeros(p.shape[0], dtype=bool)
        return F, resid, da, db, gap

    def _fb_bands(self, p, F: _Fields, st: _Step):
        """_bands (end rows fixed) and _theta_bands of the Fischer-Burmeister system, by one kernel."""
        return kern.fb_bands(p, F.h, F.f, F.fh, F.fp, F.rho, F.drho, F.m, F.theta, F.open, F.dopen, st.ur,
                             float(st.inv_dt), self.grid.dx, CONTACT_FILM_M)

    def _fb_system_reference(self, p, h0, theta, st: _Step):
        """_fb_system by the numpy field functions (the reference the kernel is tested against)."""
        grid, dx, ps = self.grid, self.grid.dx, self.p_scale
        F = _fields(p, h0, st, grid, self.lb, None, theta)
        R = _residual(p, F, st, dx)
        R[0], R[-1] = p[0], p[-1]
        a_p = p / ps
        # the gap in units of the contact film: only a node near contact takes the gap branch
        a_g = (F.h - CONTACT_FILM_M) / (FB_GAP_SCALE * CONTACT_FILM_M)
        gap = a_g < a_p
        phi, da, db = _fischer_burmeister(np.where(gap, a_g, a_p) * ps, theta, ps)
        phi[0], phi[-1] = theta[0] - 1.0, theta[-1] - 1.0      # end nodes: theta = 1
        resid = np.concatenate([R, phi, [(dx * p.sum() - st.w) / st.w]])
        return F, resid, da, db, gap

    def _fb_jacobian(self, p, F, da, db, gap, st: _Step):
        """Dense Jacobian of _fb_system's rows in the unknowns (dp / p_H, dtheta, dh0 / h_s): the full
        2 N + 1 system that _fb_step solves with the local phi rows eliminated (the tests check that
        both give the same Newton step, and this against finite differences)."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs = self.p_scale, self.h_scale
        K = grid.dense
        idx = np.arange(n)
        ends = np.zeros(n, dtype=bool)
        ends[0] = ends[-1] = True
        ap, ah = _bands(p, F, st, dx, ends)
        tsub, tdiag = _theta_bands(F, st, dx)
        m = 2 * n + 1
        J = np.zeros((m, m))
        J0 = _jacobian(ap, ah, grid, st.w, ps, hs)        # Reynolds rows (dp, dh0) and the load row
        J[:n, :n], J[:n, m - 1] = J0[:n, :n], J0[:n, n]
        J[m - 1, :n] = J0[n, :n]
        J[idx, n + idx] = tdiag
        J[idx[1:], n + idx[:-1]] = tsub[1:]
        # phi rows: d phi = da d(min(p / p_H, (h - h_c) / h_c)) - db dtheta
        g = gap & ~ends
        pr = ~gap & ~ends
        J[n + idx[pr], idx[pr]] = da[pr]
        J[n + idx[g], :n] = (da[g] / (FB_GAP_SCALE * CONTACT_FILM_M))[:, None] * K[g, :] * ps
        J[n + idx[g], m - 1] = da[g] * hs / (FB_GAP_SCALE * CONTACT_FILM_M)
        J[n + idx, n + idx] = -db
        J[n, n] = J[2 * n - 1, 2 * n - 1] = 1.0
        return J

    def _fb_step(self, p, F, resid, da, db, gap, st: _Step, krylov: bool):
        """Newton step (dp, dtheta, dh0) of the Fischer-Burmeister system with the phi rows of the
        pressure-branch nodes eliminated: there phi is local, so the node's update is written as
        dp = p_H (db t + particular), dtheta = da t + particular with one unknown t (film: t = dp / p_H;
        cavitated: t = dtheta). Only the gap-branch nodes (near an asperity contact, phi depends on the
        gap and so on every pressure) keep dp and dtheta as unknowns and their phi rows. The system has
        n + k + 1 unknowns (k gap-branch nodes, typically a few) instead of 2 n + 1."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs, hc = self.p_scale, self.h_scale, FB_GAP_SCALE * CONTACT_FILM_M
        ends = np.zeros(n, dtype=bool)
        ends[0] = ends[-1] = True
        G = np.nonzero(gap & ~ends)[0]
        k = G.shape[0]
        R, phi, eload = resid[:n], resid[n:2 * n].copy(), resid[-1]
        pb = ~gap | ends                                  # pressure-branch nodes (and the ends)
        a1, b1 = np.where(pb, da, 0.0), np.where(pb, db, 1.0)
        a1[ends], b1[ends] = 0.0, 1.0
        phi[ends] = 0.0                                    # theta = 1 at the ends (kept, not solved)
        den = np.where(pb, a1 * a1 + b1 * b1, 1.0)
        a_part = np.where(pb, -phi * a1 / den, 0.0)
        t_part = np.where(pb, phi * b1 / den, 0.0)
        ap, ah, tsub, tdiag = self._fb_bands(p, F, st)
        dp_part = ps * a_part
        Kdp = grid.deflect(dp_part)
        self.n_fft += 1
        jp = kern.band_apply(ap, dp_part) + kern.band_apply(ah, Kdp) + _theta_apply(tsub, tdiag, t_part)
        m = n + k + 1
        rhs = np.empty(m)
        rhs[:n] = -R - jp
        rhs[n:n + k] = -phi[G] - da[G] / hc * Kdp[G] if k else 0.0
        rhs[-1] = -eload - dx / st.w * dp_part.sum()
        sol = self._fb_krylov(ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs) if krylov else None
        if krylov and sol is None:
            self.n_fallback += 1          # GMRES failed: this step by dense LU
        if sol is None and self.lu_reuse:
            sol = self._fb_reuse(ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs)
        if sol is None:
            d, rs = self._fb_dense(ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs)
        else:
            d, rs = sol
        t = d[:n]
        dp = ps * (b1 * t + a_part)
        dth = a1 * t + t_part
        if k:
            dth[G] = d[n:n + k]
        dth[ends] = 0.0
        # merit weights: the rows' scales (Reynolds, load) and 1 for phi
        self.row_scale = np.concatenate([rs[:n], np.ones(n), rs[-1:]])
        return dp, dth, d[-1] * hs

    def _fb_dense(self, ap, ah, tsub, tdiag, a1, b1, G, da, db, st: _Step, rhs):
        """The system of _fb_step by dense LU, with the nodes cavitated at p = 0 (b1 = 0, about half the
        grid in a rough contact: the outlet and the pockets between asperities) eliminated first.
        Their t columns have no elastic (dense) part, only A_theta a1 at rows j and j + 1: in a run of
        such nodes the rows are a lower bidiagonal system in its t (the fill fraction transported
        through the run), solved for every other unknown and substituted into the row after the run.
        The dense part dropped is b1 <= FB_ELIMINATE_B1 (1e-12) of a column's, so the step is the full
        LU's to round-off; the LU shrinks to the n - |S| + k + 1 remaining unknowns (measured: N = 1024,
        Rq 0.66 um: 1045 -> about 500)."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs, hc = self.p_scale, self.h_scale, FB_GAP_SCALE * CONTACT_FILM_M
        k = G.shape[0]
        m = n + k + 1
        drop = (b1 <= FB_ELIMINATE_B1) & (a1 > 0.5) & (tdiag != 0.0)
        drop[0] = drop[-1] = False
        S = np.nonzero(drop)[0]
        keep = np.nonzero(~drop)[0]
        col_of = np.full(n, -1, dtype=np.int64)
        col_of[keep] = np.arange(keep.size)
        mr = keep.size + k + 1
        J = np.empty((m, mr))
        sdiag, ssub = np.empty(n), np.empty(n)
        rs = kern.fb_jacobian(ap, ah, grid.kern, tsub, tdiag, a1, b1, G, da, db, col_of, dx / st.w, ps, hs, hc,
                              J, sdiag, ssub)
        self.n_factor += 1
        # rows of S: L t_S + J[S] x = b[S], L lower bidiagonal (sub-diagonal inside a run only)
        kern.eliminate_runs(J, np.zeros(m), S, sdiag, ssub)
        rows = np.concatenate([keep, np.arange(n, m)])
        if self.lu_reuse and FB_SINGLE_LU:
            # single precision (LU and the eliminated rows): half the factorisation's time and half the
            # memory traffic of each solve, which is bandwidth-bound; the step is then solved by GMRES on
            # the exact system with this factorisation as the preconditioner (as a reused one is)
            lu, piv, info = lapack.sgetrf(J[rows].astype(np.float32), overwrite_a=True)
            if info == 0 and np.isfinite(lu).all():
                f = _FBFactor(n, G, S, keep, rows, sdiag, ssub, J[S].astype(np.float32), (lu, piv), rs)
                self.fb_factor = f
                d, _, ok = self._fb_gmres(f, ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs)
                if ok:
                    return d, rs
                self.n_single_fail += 1           # J itself is intact (the LU was of a copy): factorise it in double
        lu, piv, _ = lapack.dgetrf(J[rows], overwrite_a=True)   # LAPACK directly: scipy's wrappers cost ~1/3 of a small LU
        f = _FBFactor(n, G, S, keep, rows, sdiag, ssub, J[S], (lu, piv), rs)
        if self.lu_reuse:
            self.fb_factor = f
        return f.solve(rhs * rs), rs

    def _fb_reuse(self, ap, ah, tsub, tdiag, a1, b1, G, da, db, st: _Step, rhs):
        """The system of _fb_step by GMRES preconditioned with the last dense factorisation (_FBFactor,
        of an earlier Newton iteration or time step, in its own row scales). Returns (d, row scales) or
        None: the gap-branch nodes changed since (bordering the changed ones onto the old
        factorisation by a Schur complement was measured slower: 184 against 163 ms a step), or GMRES
        did not converge in REUSE_GMRES_MAX iterations; the caller then factorises afresh. A
        factorisation that needed more than REUSE_REFRESH_ITS iterations is dropped after the solve."""
        f = self.fb_factor
        if f is None or not np.array_equal(f.G, G):
            return None
        rs = f.rs
        d, its, ok = self._fb_gmres(f, ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs)
        if not ok or its > REUSE_REFRESH_ITS:
            self.fb_factor = None
        return (d, rs) if ok else None

    def _fb_gmres(self, f: _FBFactor, ap, ah, tsub, tdiag, a1, b1, G, da, db, st: _Step, rhs):
        """GMRES on _fb_step's exact system in f's row scales, preconditioned by the factorisation f
        (inexact Newton tolerance). Returns (d, iterations, converged)."""
        rs = f.rs
        op = self._fb_operator(ap, ah, tsub, tdiag, a1, b1, G, da, db, st)
        rtol = min(KRYLOV_NEWTON_RTOL_MAX, max(KRYLOV_NEWTON_RTOL, 1e-2 * self.last_step))
        d, its, ok = _gmres(lambda v: op(v) * rs, f.solve, rhs * rs, rtol, REUSE_GMRES_MAX, 1)
        self.n_gmres += its
        self.n_fft += its
        return d, its, ok

    def _fb_operator(self, ap, ah, tsub, tdiag, a1, b1, G, da, db, st: _Step):
        """The matrix of _fb_step's system as a product (unscaled rows; deflection by FFT)."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs, hc = self.p_scale, self.h_scale, FB_GAP_SCALE * CONTACT_FILM_M
        k = G.shape[0]
        m = n + k + 1

        def mv(v):
            t, w, z = v[:n], v[n:n + k], v[-1]
            dp = ps * b1 * t
            dth = a1 * t
            if k:
                dth[G] = w
            Kdp = grid.deflect(dp)
            y = np.empty(m)
            y[:n] = kern.band_apply(ap, dp) + kern.band_apply(ah, Kdp + z * hs) + _theta_apply(tsub, tdiag, dth)
            if k:
                y[n:n + k] = da[G] / hc * (Kdp[G] + z * hs) - db[G] * w
            y[-1] = dx / st.w * dp.sum()
            return y
        return mv

    def solve_fb(self, p, h0, st: _Step, where: str, max_iter: int | None = None, krylov: bool | None = None,
                 theta=None, travel_nodes: float = 0.0, guess=None):
        """Newton for one step with mass-conserving (JFO) cavitation and asperity contact as one
        complementarity (complementarity "fischer_burmeister"). Unknowns: p, the fill fraction theta
        of every node and h0. Rows: Reynolds with the mass rho theta h; for every node
        phi(min(p / p_H, (h - h_c) / h_c), 1 - theta) = 0 (Fischer-Burmeister): a node is in full film
        (theta = 1, p >= 0, h >= h_c), cavitated (p = 0, theta <= 1) or an asperity contact (h = h_c,
        p >= 0, theta <= 1: the gap closed to the contact film, its fluid content from its own mass
        balance); and the load balance. No node classes switch: the discrete solution is a root of
        one semismooth system (Woloszynski et al. 2015 solve the JFO complementarity the same way)."""
        n = self.grid.n
        krylov = self.krylov_newton if krylov is None else krylov
        # semismooth Newton can wander for a while before it locks onto the solution's node branches
        # (measured: a 1700 Hz Rq 0.66 substep converged after 94 iterations, quadratically in the last 6)
        max_iter = FB_MAX_NEWTON if max_iter is None else max_iter
        # start from the fill fractions of the state p belongs to (None: a full film)
        theta = np.ones(n) if theta is None else np.minimum(theta, 1.0)
        theta[0] = theta[-1] = 1.0
        self.warm_used = False
        if guess is not None:
            gp, gh0, gth = guess
            try:
                out = self._fb_newton(gp, gh0, np.minimum(gth, 1.0), st, where, self._warm_budget(), krylov)
                self.warm_used = True
                return out
            except ConvergenceError:
                self.n_warm_fail += 1
        out = self._fb_cold(p, h0, theta, st, where, max_iter, krylov, travel_nodes)
        self.cold_iterations += out[3]
        self.cold_steps += 1
        return out

    def _warm_budget(self) -> int:
        """Newton iterations allowed from a warm-start guess (see WARM_MAX_NEWTON_CAP)."""
        mean = self.cold_iterations / self.cold_steps if self.cold_steps else 0.0
        return int(min(WARM_MAX_NEWTON_CAP, max(WARM_MAX_NEWTON, round(mean))))

    def _fb_cold(self, p, h0, theta, st: _Step, where: str, max_iter: int, krylov: bool, travel_nodes: float):
        """solve_fb from the transported, gap-closed previous state, or from that state itself."""
        if FB_PREDICT:
            # the predicted start: the previous state carried with the surfaces' travel (roughness
            # features and their pressure move with them; measured, N = 1024, Rq 0.66 um, 20-step
            # windows: 17.2 -> 10.5 Newton iterations a step at the pitch point, 17.7 -> 12.3 near the
            # SAP, same solution), its gaps closed. If Newton fails from it, the previous state itself
            # (measured: one step of a 1450 Hz engagement failed every split from the predicted start
            # and converged unsplit from the plain one, on the same solution as its neighbours' runs)
            pt, tt = _transport(p, travel_nodes), _transport(theta, travel_nodes)
            pt[0] = pt[-1] = 0.0
            tt[0] = tt[-1] = 1.0
            try:
                return self._fb_newton(self._close_gaps(pt, h0, st), h0, tt, st, where, max_iter, krylov)
            except ConvergenceError:
                self.n_predict_retry += 1
        return self._fb_newton(p, h0, theta, st, where, max_iter, krylov)

    def _fb_newton(self, p, h0, theta, st: _Step, where: str, max_iter: int, krylov: bool):
        """The Newton iteration of solve_fb from (p, h0, theta)."""
        n = self.grid.n
        ps = self.p_scale
        if FB_NEWTON_KERNEL and not krylov and not self.lu_reuse and n <= DENSE_DEFLECTION_MAX_N and not DEBUG:
            return self._fb_newton_kernel(p, h0, theta, st, where, max_iter)
        cap = MAX_STEP * max(1.0, float(p.max()) / ps)
        F, resid, da, db, gap = self._fb_system(p, h0, theta, st)
        mx = math.inf
        self.last_step = 1.0
        merits = []
        for it in range(max_iter):
            dp, dth, dh0 = self._fb_step(p, F, resid, da, db, gap, st, krylov)
            rs = self.row_scale
            # the cap applies to the fill fractions too (measured: capping only dp, or clipping theta,
            # or bounding its step by 1 take 14-66 % more Newton iterations)
            mx = max(np.abs(dp).max() / ps, np.abs(dth).max())
            lam = 1.0 if mx < cap else cap / mx
            m0 = np.linalg.norm(resid * rs)
            # nonmonotone acceptance (Grippo, Lampariello & Lucidi 1986): against the largest of the last
            # FB_NONMONOTONE merits, so that a step across a kink of the semismooth system that raises
            # the merit once is not cut down to 1/128
            merits.append(m0)
            mref = max(merits[-FB_NONMONOTONE:])
            for trial in range(FB_LINE_SEARCH):
                if trial:
                    lam *= 0.5
                pt, tt, ht = p + lam * dp, theta + lam * dth, h0 + lam * dh0
                if it < FB_PROJECT_CONTACT_FILL:
                    msk = gap & (tt > 1.0) & (dth > 0.0)
                    tt[msk] = np.maximum(1.0, theta[msk])
                if FB_PROJECT_FILL_BOUND:
                    np.minimum(tt, 1.0, out=tt, where=~gap)
                Ft, rt, dat, dbt, gt = self._fb_system(pt, ht, tt, st)
                if np.linalg.norm(rt * rs) <= (1.0 - 1e-4 * lam) * mref or mx * lam < TOL_DP:
                    break
            # the last trial is taken (its fields are the ones kept: h0 must be that trial's too;
            # measured: taking h0 half a trial further made the reduced grid's rough steps wander,
            # 250 Newton iterations a step and 23 of 28 steps split, against 26 and none)
            p, theta, h0 = pt, tt, ht
            F, resid, da, db, gap = Ft, rt, dat, dbt, gt
            self.last_step = mx
            self.n_iter += 1
            eload = abs(resid[-1])
            if DEBUG:
                print(f"  fb it {it} mx {mx:.3e} lam {lam:.2f} eload {eload:.2e} |phi| {np.abs(resid[n:-1]).max():.2e} "
                      f"cavitated {int(((theta < 1 - 1e-9) & ~gap).sum())} gap-branch {int(gap.sum())} "
                      f"theta min {theta.min():.3f} h min {F.h.min():.2e}")
            if mx * lam < TOL_DP and mx < 10 * TOL_DP and eload < TOL_LOAD:
                # the solution: p >= 0, h >= h_c and theta <= 1 to the Newton tolerance; clip the round-off
                p = np.maximum(p, 0.0)
                theta = np.minimum(theta, 1.0)
                F = self._fb_system(p, h0, theta, st)[0]
                F.contact = F.h <= CONTACT_FILM_M * (1.0 + 1e-6)
                return p, h0, F, it + 1, mx, eload
        raise ConvergenceError(where, mx, f"Newton (Fischer-Burmeister, JFO) did not converge in {max_iter} "
                               f"iterations; load error {abs(resid[-1]):.2e}")

    def _fb_newton_kernel(self, p, h0, theta, st: _Step, where: str, max_iter: int):
        """_fb_newton's iteration on a small grid by one kernel (ehl_kernels.fb_newton_dense: the same
        steps, line search and tests; dense deflection and LU)."""
        grid, lb = self.grid, self.lb
        parabola = grid.x * grid.x / (2.0 * st.req)
        m_old = st.m_old if st.inv_dt else parabola
        try:
            ok, p, theta, h0, its, mx, eload, n_sys = kern.fb_newton_dense(
                np.ascontiguousarray(p, dtype=float), float(h0), np.ascontiguousarray(theta, dtype=float),
                grid.dense, grid.kern, parabola, st.rough, m_old, float(st.inv_dt), st.ur, st.us, grid.dx, st.w,
                self.p_scale, self.h_scale, int(max_iter), CONTACT_FILM_M, FB_GAP_SCALE, OPEN_WIDTH,
                FB_ELIMINATE_B1, MAX_STEP, TOL_DP, TOL_LOAD, FB_LINE_SEARCH, FB_NONMONOTONE,
                lb.eta0, lb.ln_term, lb.z, lb.p0, lb.rho0, lb.tau0, FB_PROJECT_CONTACT_FILL,
                FB_PROJECT_FILL_BOUND)
        except np.linalg.LinAlgError:            # a singular Newton matrix: this start fails (splits follow)
            raise ConvergenceError(where, math.inf, "Newton (Fischer-Burmeister, JFO): singular Newton matrix") from None
        self.n_iter += its
        self.n_factor += its
        self.n_fft += n_sys + its
        self.last_step = mx
        if not ok:
            raise ConvergenceError(where, mx, f"Newton (Fischer-Burmeister, JFO) did not converge in {max_iter} "
                                   f"iterations; load error {eload:.2e}")
        p = np.maximum(p, 0.0)
        theta = np.minimum(theta, 1.0)
        F = self._fb_system(p, h0, theta, st)[0]
        F.contact = F.h <= CONTACT_FILM_M * (1.0 + 1e-6)
        return p, h0, F, its, mx, eload

    def _close_gaps(self, p, h0, st: _Step, rounds: int = 10):
        """Predictor: the moved roughness, under the previous pressure, leaves nodes below the contact
        film (measured: gaps of -50 nm, ten contact films, at N = 746, Rq 0.3 um), from which the
        semismooth Newton wandered for tens of iterations. Add the pressure dp >= 0 at those nodes that
        brings them back to h_c (the small elastic contact problem K_AA dp_A = h_c - h_A; nodes with
        dp < 0 leave A, nodes the deflection closes join it)."""
        grid = self.grid
        h = _film(p, h0, st, grid)
        self.n_fft += 1
        hc = CONTACT_FILM_M
        act = h < hc
        act[0] = act[-1] = False
        if not act.any():
            return p
        dp = np.zeros_like(p)
        for _ in range(rounds):
            A = np.nonzero(act)[0]
            dA = np.linalg.solve(grid.kern[np.abs(A[:, None] - A[None, :])], hc - h[A])
            dp[:] = 0.0
            dp[A] = dA
            neg = dA < 0.0
            hn = h + grid.deflect(dp)
            self.n_fft += 1
            new = (hn < hc * (1.0 - 1e-9)) & ~act
            new[0] = new[-1] = False
            if not neg.any() and not new.any():
                break
            act[A[neg]] = False
            act |= new
            if not act.any():
                return p
        return p + np.maximum(dp, 0.0)

    def _fb_krylov(self, ap, ah, tsub, tdiag, a1, b1, G, da, db, st, rhs):
        """The system of _fb_step by right-preconditioned GMRES (matrix-free: deflection by FFT).
        Preconditioner: the band |i - j| <= KRYLOV_BAND of the n x n block (t unknowns, Reynolds rows),
        with the bordering (theta columns and phi rows of the gap-branch nodes, the h0 column and the
        load row) eliminated exactly by a small Schur complement. Returns (d, row scales) or None."""
        grid, n, dx = self.grid, self.grid.n, self.grid.dx
        ps, hs, q = self.p_scale, self.h_scale, KRYLOV_BAND
        hc = FB_GAP_SCALE * CONTACT_FILM_M
        k = G.shape[0]
        m = n + k + 1
        ab = np.zeros((3 * q + 1, n))
        col = np.empty(n)
        rsb = np.empty(n + 1)
        kern.banded_jacobian(ap, ah, grid.kern, q, ps, hs, ab, col, rsb)
        ab *= b1[None, :]                                   # column j of the band storage is column j
        ab[2 * q] += rsb[:n] * tdiag * a1
        ab[2 * q + 1, :-1] += rsb[1:n] * tsub[1:] * a1[:-1]
        rs = np.empty(m)
        rs[:n] = rsb[:n]
        Kg = grid.dense[G] if k else np.zeros((0, n))        # k rows of K (k is a few)
        for r in range(k):
            g = G[r]
            rs[n + r] = 1.0 / max(abs(da[g]) / hc * ps * np.abs(Kg[r] * b1).max(), abs(db[g]),
                                  abs(da[g]) * hs / hc, 1e-300)
        rs[-1] = st.w / (dx * ps)
        # bordering in the scaled system: C (n x (k+1)) columns, D ((k+1) x n) rows, E corner
        C = np.zeros((n, k + 1))
        for r in range(k):
            g = G[r]
            C[g, r] = rs[g] * tdiag[g]
            if g + 1 < n:
                C[g + 1, r] = rs[g + 1] * tsub[g + 1]
        C[:, k] = col
        D = np.zeros((k + 1, n))
        E = np.zeros((k + 1, k + 1))
        for r in range(k):
            g = G[r]
            D[r] = rs[n + r] * da[g] / hc * ps * Kg[r] * b1
            E[r, r] = -rs[n + r] * db[g]
            E[r, k] = rs[n + r] * da[g] * hs / hc
        D[k] = rs[-1] * dx / st.w * ps * b1
        lu, piv, info = lapack.dgbtrf(ab, q, q, overwrite_ab=True)
        if info != 0:
            return None
        Y = np.empty((n, k + 1))
        for c in range(k + 1):
            Y[:, c], _ = lapack.dgbtrs(lu, q, q, C[:, c], piv)
        S = E - D @ Y
        try:
            Slu = sla.lu_factor(S, check_finite=False)
        except (ValueError, np.linalg.LinAlgError):
            return None
        if not np.all(np.isfinite(Slu[0])):
            return None
        self.n_factor += 1

        def psolve(r):
            y1, _ = lapack.dgbtrs(lu, q, q, r[:n], piv)
            s = sla.lu_solve(Slu, r[n:] - D @ y1, check_finite=False)
            return np.concatenate([y1 - Y @ s, s])

        op = self._fb_operator(ap, ah, tsub, tdiag, a1, b1, G, da, db, st)

        def mv(v):
            return op(v) * rs

        rtol = min(KRYLOV_NEWTON_RTOL_MAX, max(KRYLOV_NEWTON_RTOL, 1e-2 * self.last_step))
        d, its, ok = _gmres(mv, psolve, rhs * rs, rtol, KRYLOV_NEWTON_MAX, KRYLOV_RESTARTS)
        self.n_gmres += its
        self.n_fft += its
        return (d, rs) if ok else None

    def solve(self, p, h0, st: _Step, where: str, max_iter: int | None = None, freeze_after: int = FREEZE_AFTER,
              cav=None, krylov: bool | None = None, method: str | None = None, theta=None,
              travel_nodes: float = 0.0, guess=None):
        """Newton for one step; krylov chooses the linear solver (None: the solver's own choice),
        method the complementarity (None: the solver's). "fischer_burmeister": solve_fb (cav is not
        used; theta, the fill fractions of the state p belongs to, is the first guess; travel_nodes,
        the rolling travel over the step in nodes, moves that guess with the surfaces; guess, a
        (p, h0, theta) tried first)."""
        self.warm_used = False
        if (method or self.complementarity) == "fischer_burmeister":
            return self.solve_fb(p, h0, st, where, max_iter, krylov, theta, travel_nodes, guess)
        krylov = self.krylov_newton if krylov is None else krylov
        grid, lb = self.grid, self.lb
        n, dx = grid.n, grid.dx
        ps = self.p_scale
        max_iter = MAX_NEWTON if max_iter is None else max_iter
        last_dp = math.inf
        stalled = False
        mx = eload = math.inf
        frozen = False
        releases = 0
        released = np.zeros(n, dtype=bool)
        self.last_step = 1.0
        cap = MAX_STEP * max(1.0, float(p.max()) / ps)   # rough contacts: asperity pressures of several p_H
        fixed = (p <= 0.0) if cav is None else cav.copy()
        fixed[0] = fixed[-1] = True
        for it in range(max_iter):
            F = _fields(p, h0, st, grid, lb, fixed)
            self.n_fft += 1
            R = _residual(p, F, st, dx)
            if not frozen:
                jdiag = _diag(p, F, st, dx, grid.kern[0])
                fixed = p + R / np.abs(jdiag) <= 0.0
                fixed[0] = fixed[-1] = True
                frozen = it + 1 >= freeze_after
                if not np.array_equal(fixed, F.cav):    # the carried mass depends on the set
                    F.cav = fixed
                    F.carry = kern.carried_mass(F.m, F.rho * CONTACT_FILM_M, fixed)
                    R = _residual(p, F, st, dx)
            R[fixed] = p[fixed]
            eload = (dx * p.sum() - st.w) / st.w
            # a Krylov step always uses the current Jacobian; the dense path factors only when needed
            fresh = krylov or self.lu is None or stalled or (REFACTOR_ON_SET_CHANGE and not WOODBURY
                                                   and not np.array_equal(fixed, self.fixed))
            if fresh and not krylov:
                self._factor(p, F, st, fixed)
            res = -np.concatenate([R, [eload]])
            d = None
            if krylov:                       # every Krylov step uses the current Jacobian
                d = self._krylov_step(p, F, st, fixed, res)
                if d is None:                # GMRES failed: this step by dense LU
                    self.n_fallback += 1
                    self._factor(p, F, st, fixed)
                    d = sla.lu_solve(self.lu, res * self.row_scale, check_finite=False)
            if d is None:
                d = self._lin_solve(p, F, st, fixed, res)
                if d is None:
                    self._factor(p, F, st, fixed)
                    fresh = True
                    d = sla.lu_solve(self.lu, res * self.row_scale, check_finite=False)
            mx = np.abs(d[:n]).max()
            if not fresh and mx > 0.5 * last_dp:
                # the reused Jacobian does not contract: refactor at this iterate and redo the step
                self._factor(p, F, st, fixed)
                fresh = True
                d = sla.lu_solve(self.lu, res * self.row_scale, check_finite=False)
                mx = np.abs(d[:n]).max()
            dp = d[:n] * ps
            dh0 = d[n] * self.h_scale
            lam = 1.0 if mx < cap else cap / mx   # damping: no step above `cap` reference pressures
            # backtracking on the scaled residual norm (same node classes), a few halvings at most
            m0 = np.linalg.norm(res * self.row_scale)
            for _ in range(LINE_SEARCH):
                pt = np.maximum(p + lam * dp, 0.0)
                Ft = _fields(pt, h0 + lam * dh0, st, grid, lb, fixed)
                self.n_fft += 1
                Rt = _residual(pt, Ft, st, dx)
                Rt[fixed] = pt[fixed]
                et = (dx * pt.sum() - st.w) / st.w
                mt = np.linalg.norm(np.concatenate([Rt, [et]]) * self.row_scale)
                if mt <= (1.0 - 1e-4 * lam) * m0 or mx * lam < TOL_DP:
                    break
                lam *= 0.5
            p = p + lam * dp
            self.last_step = mx
            if frozen:
                fixed = fixed | (p < 0.0)
            p = np.maximum(p, 0.0)                # projection onto p >= 0
            h0 = h0 + lam * dh0
            self.n_iter += 1
            eload = abs(dx * p.sum() - st.w) / st.w
            if DEBUG:
                im = int(np.argmax(np.abs(dp)))
                print(f"  im {im} p {p[im]/ps:.3f} h {F.h[im]:.3e} c {F.contact[im]} fx {fixed[im]} dp {dp[im]/ps:.3f} "
                      f"h_nbr {np.array2string(F.h[im-2:im+3], precision=2)} p_nbr {np.array2string(p[im-2:im+3]/ps, precision=2)}")
                print(f"  it {it} mx {mx:.3e} lam {lam:.2f} eload {eload:.2e} fixed {fixed.sum()} "
                      f"contact {F.contact.sum()} fresh {fresh}")
            if mx * lam < TOL_DP and mx < 10 * TOL_DP and eload < TOL_LOAD:
                F = _fields(p, h0, st, grid, lb, fixed)
                self.n_fft += 1
                # complementarity check: a node held at p = 0 must not want a positive pressure
                Rc = _residual(p, F, st, dx)
                jd = np.abs(_diag(p, F, st, dx, grid.kern[0]))
                # ... nor may it hold interpenetrating surfaces (h < 0: a closed gap carries load)
                viol = fixed & ((Rc / jd > TOL_CAV * ps) | (F.h < 0.0)) & ~released
                viol[0] = viol[-1] = False      # a node released once and held again is degenerate (p = 0, R = 0)
                if not viol.any():
                    return p, h0, F, it + 1, mx, eload
                if releases >= MAX_RELEASES:
                    raise ConvergenceError(where, float((Rc / jd)[viol].max() / ps),
                                           f"{int(viol.sum())} cavitated nodes violate p >= 0, R <= 0")
                releases += 1
                released |= viol
                fixed = fixed & ~viol
                last_dp = math.inf
                continue
            stalled = (not fresh) and mx > CHORD_RATE * last_dp   # the reused Jacobian contracts too slowly
            last_dp = mx
        raise ConvergenceError(where, mx, f"Newton did not converge in {max_iter} iterations; load error {eload:.2e}")


# ----------------------------------------------------------------------------------------------
# outputs

@dataclass(frozen=True)
class SteadyEHLResult:
    h_central_m: float
    h_min_m: float
    p_max_pa: float
    friction_coefficient: float
    hertz_half_width_m: float
    x_m: np.ndarray
    p_pa: np.ndarray
    h_m: np.ndarray
    hertz_pressure_pa: float = 0.0
    grid_points: int = 0
    dx_m: float = 0.0
    newton_iterations: int = 0
    load_balance_error: float = 0.0
    friction_form: str = "paper"


@dataclass(frozen=True)
class EngagementStates:
    """The solved state (p, theta, h0) of every time step of a Fischer-Burmeister engagement, kept
    to start the next feedback's engagement from (solve_engagement warm_start): in the Eq. 12 loop
    the loads change by 1e-3 .. 1e-6 from one feedback to the next, so each step's previous solution
    is a much closer first guess than the step before it. float32 (a first guess needs no more)."""
    p_pa: np.ndarray       # (steps, N)
    theta: np.ndarray      # (steps, N)
    h0_m: np.ndarray       # (steps,)
    solved: np.ndarray     # (steps,) bool: in contact and solved by Fischer-Burmeister
    load_n_per_m: np.ndarray  # (steps,) the step's W_T / b then


@dataclass(frozen=True)
class EngagementDiscretization:
    """The grid and time steps of an engagement, handed to the next Eq. 12 feedback
    (solve_engagement(discretization=...); kept by rough engagements) so that the loop's EHL map is
    one discrete map: chosen afresh each feedback, the rule's step count (ceil(T max|u| / dx)) and the domain (amax of the peak load)
    moved with the dynamics (measured, 2900 Hz Rq 0.66 um, reduced grid: 1158, 1135, 1137, 1138, 1137
    steps in the first five feedbacks), which resampled the time history at every feedback, jumped the
    outputs by the discretisation error and made every warm start unusable."""
    amax_m: float            # half-width defining the domain -2.5 amax .. 1.5 amax
    grid_points: int
    steps: int               # time intervals of the engagement
    t_start_s: float
    t_end_s: float
    rough: bool
    options_key: tuple       # (grid_points, max_dx_m, steps_per_engagement, rough_cells_per_step) of the EHLOptions that chose it


@dataclass(frozen=True)
class EngagementResult:
    """One engagement from SAP to tip, at the EHL time steps (native resolution)."""
    time_s: np.ndarray
    engagement_position: np.ndarray     # s [mesh periods]
    sliding_friction_n: np.ndarray      # Fs (10d)
    rolling_friction_n: np.ndarray      # Fr (10e)
    mesh_damping_ns_per_m: np.ndarray   # cm (10c)
    f1_n: np.ndarray                    # F1 (9a) from the actual shear
    f2_n: np.ndarray                    # F2 (9b)
    h_min_m: np.ndarray                 # nan where the teeth are apart
    h_central_m: np.ndarray
    p_max_pa: np.ndarray
    asperity_load_fraction: np.ndarray
    load_balance_error: np.ndarray
    in_contact: np.ndarray              # False where W_T ~ 0 (no EHL solve, zero outputs)
    friction_form: str
    grid_points: int
    dx_m: float
    dt_s: float
    newton_iterations: np.ndarray
    x_m: np.ndarray
    snapshot_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    snapshot_p_pa: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    snapshot_h_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    friction_power_w: np.ndarray | None = None
    step_splits: np.ndarray | None = None   # 2**k substeps were needed at that step (0: none;
                                            # MAX_SPLIT + 1: solved by the active-set fallback)
    notes: tuple = ()
    elapsed_s: float = 0.0
    factorizations: int = 0
    complementarity: str = "active_set"     # the cavitation/contact formulation used (EHLOptions)
    states: EngagementStates | None = None  # with keep_states: every step's solution (warm_start of the next)
    warm_steps: int = 0                     # steps whose Newton started from warm_start and converged there
    discretization: EngagementDiscretization | None = None   # to hand to the next feedback

    def to_lubrication(self, s_grid) -> PairLubrication:
        """cm, Fs, Fr resampled (linearly) onto the dynamics' engagement positions s_grid."""
        s = np.asarray(s_grid, dtype=float)
        g = self.engagement_position
        inside = (s >= g[0] - 1e-12) & (s <= g[-1] + 1e-12)
        def rs(a):
            return np.where(inside, np.interp(s, g, a), 0.0)
        return PairLubrication(s, np.maximum(rs(self.mesh_damping_ns_per_m), 0.0), rs(self.sliding_friction_n),
                               rs(self.rolling_friction_n))


def _couette(F: _Fields, du, lb: _Lub, form: str):
    h = np.maximum(np.where(F.contact, CONTACT_FILM_M, F.h), CONTACT_FILM_M)
    if form == "eyring":
        return lb.tau0 * np.arcsinh(F.eta * du / (lb.tau0 * h))
    return F.etas * du / h


def _film_weight(F: _Fields) -> np.ndarray:
    """Share of film (viscous) shear at each node: 0 at contact nodes, 1 elsewhere (active set), or
    a smoothstep from 0 at h_c to 1 at (1 + FRICTION_BLEND_WIDTH) h_c (Fischer-Burmeister)."""
    if F.open is None:
        return (~F.contact).astype(float)
    return _smoothstep(F.h, FRICTION_BLEND_WIDTH * CONTACT_FILM_M)[0]


def _forces(p, F: _Fields, st: _Step, u1k: float, u2k: float, grid: Grid, lb: _Lub, face: float, form: str):
    """(cm, Fs, Fr, F1, F2, friction power from the grid) for one solved step.

    Each node's shear is the film's (weight w) plus boundary friction mu_b p (weight 1 - w). Active
    set: w = 0 at contact nodes (h <= h_c), 1 elsewhere. Fischer-Burmeister: w = smoothstep from 0 at
    h_c to 1 at (1 + FRICTION_BLEND_WIDTH) h_c (_film_weight), so that the forces are continuous where a node closes
    to a contact (the switch from viscous to boundary shear at one node changed Fs by 50 % for a
    1e-8 load change, measured on a rough window)."""
    area = grid.dx * face
    w = _film_weight(F)
    wb = 1.0 - w
    h = np.maximum(np.where(F.contact, CONTACT_FILM_M, F.h), CONTACT_FILM_M)
    dpdx = np.gradient(p, grid.dx)
    cm = area * np.sum(w * F.etas / h)
    du_k = u2k - u1k
    du = st.u2 - st.u1
    tb_k = lb.mu_b * p * np.sign(du_k)
    tb = lb.mu_b * p * np.sign(du)
    fs = area * np.sum(wb * tb_k + w * _couette(F, du_k, lb, form))
    roll = 0.5 * h * dpdx
    fr = area * np.sum(w * roll)
    tcv = _couette(F, du, lb, form)
    tc = np.sum(w * tcv)
    f1 = area * (tc - np.sum(w * roll) + np.sum(wb * tb))
    f2 = area * (tc + np.sum(w * roll) + np.sum(wb * tb))
    # power dissipated, summed node by node: tau at the surfaces times their velocities
    tv1 = w * (tcv - roll)
    tv2 = w * (tcv + roll)
    power = area * np.sum(tv2 * st.u2 - tv1 * st.u1 + wb * tb * du)
    return cm, fs, fr, f1, f2, power


# ----------------------------------------------------------------------------------------------
# steady smooth contact

def _initial_guess(grid: Grid, w: float, req: float, ur: float, lub: LubricantState):
    a = float(hertz.half_width(w, req, grid.e_prime))
    p = hertz.pressure_distribution(grid.x, w, req, grid.e_prime)
    p *= w / (grid.dx * p.sum())
    hc, hmin = hertz.pan_hamrock_film(w, req, ur, lub.eta0_pa_s, lub.alpha_per_pa, grid.e_prime)
    gap = grid.x**2 / (2 * req) + grid.deflect(p)
    inside = np.abs(grid.x) < a
    h0 = max(hc, 2 * CONTACT_FILM_M) - gap[inside].mean()
    return p, h0, a


def _steady_solve(grid: Grid, lb: _Lub, lub: LubricantState, w: float, req: float, u1: float, u2: float,
                  rough: np.ndarray | None, where: str, linear_solver: str = "auto"):
    ur = 0.5 * (u1 + u2)
    p, h0, a = _initial_guess(grid, w, req, ur, lub)
    ph = float(hertz.max_pressure(w, req, grid.e_prime))
    st = _Step(w, req, u1, u2, np.zeros(grid.n) if rough is None else rough, 0.0, None)
    solver = _Solver(grid, lb, ph, a * a / req, linear_solver)
    try:
        p, h0, F, its, res, eload = solver.solve(p, h0, st, where, MAX_NEWTON_START, MAX_NEWTON_START - 40)
    except ConvergenceError:
        # heavy piezoviscous cases: continuation in speed from a thicker, better conditioned film
        its = 0
        p, h0, _ = _initial_guess(grid, w, req, 8.0 * ur, lub)
        for fac in (8.0, 4.0, 2.0, 1.4, 1.0):
            stc = _Step(w, req, u1 * fac, u2 * fac, st.rough, 0.0, None)
            solver.lu = None
            p, h0, F, it, res, eload = solver.solve(p, h0, stc, where + f" (speed continuation x{fac:g})",
                                                    MAX_NEWTON_START, MAX_NEWTON_START - 40)
            its += it
    return p, h0, F, its, eload, solver


def solve_steady_smooth(load_per_width_n_per_m: float, radius_m: float, rolling_speed_m_s: float, slide_roll: float,
                        lub: LubricantState, gear: GearPair, options: EHLOptions) -> SteadyEHLResult:
    """Steady smooth isothermal line contact (slide_roll = us / ur)."""
    from .errors import check_range
    w = check_range("load_per_width_n_per_m", load_per_width_n_per_m, 0.0, 1e8, lo_open=True, unit="N/m")
    r = check_range("radius_m", radius_m, 0.0, 10.0, lo_open=True, unit="m")
    ur = check_range("rolling_speed_m_s", rolling_speed_m_s, 0.0, 1e3, lo_open=True, unit="m/s")
    sr = check_range("slide_roll", slide_roll, -2.0, 2.0, lo_open=True, hi_open=True)
    ep = hertz.effective_modulus(gear.youngs_modulus_pa, gear.poisson_ratio)
    a = float(hertz.half_width(w, r, ep))
    grid = Grid(a, options.grid_points, ep)
    lb = _Lub.of(lub)
    us = sr * ur
    u1, u2 = ur + 0.5 * us, ur - 0.5 * us
    p, h0, F, its, eload, _ = _steady_solve(grid, lb, lub, w, r, u1, u2, None, "steady solve", options.linear_solver)
    st = _Step(w, r, u1, u2, np.zeros(grid.n), 0.0, None)
    cm, fs, fr, f1, f2, _ = _forces(p, F, st, u1, u2, grid, lb, 1.0, options.friction_form)
    # traction on the faster surface, positive when it resists that surface's motion
    mu = (-f1 if u1 >= u2 else f2) / w
    press = p > 0
    return SteadyEHLResult(
        h_central_m=float(np.interp(0.0, grid.x, F.h)),
        h_min_m=float(F.h[press | (grid.x > 0) & (grid.x < 1.2 * a)].min()),
        p_max_pa=float(p.max()), friction_coefficient=float(mu), hertz_half_width_m=a,
        x_m=grid.x.copy(), p_pa=p, h_m=F.h.copy(), hertz_pressure_pa=float(hertz.max_pressure(w, r, ep)),
        grid_points=grid.n, dx_m=grid.dx, newton_iterations=its, load_balance_error=float(eload),
        friction_form=options.friction_form)


# ----------------------------------------------------------------------------------------------
# transient engagement

def _time_grid(kin: PairKinematics, dx: float, rough: bool, options: EHLOptions, steps: int | None = None):
    """Uniform time steps over the engagement: `steps` intervals if given (a kept discretisation), else the rule."""
    t_kin = kin.time_s
    t0, t1 = float(t_kin[0]), float(t_kin[-1])
    T = t1 - t0
    if steps is not None:
        n = steps
    elif options.steps_per_engagement > 0:
        n = options.steps_per_engagement
    elif rough:
        umax = float(max(np.abs(kin.u1_m_s).max(), np.abs(kin.u2_m_s).max()))
        n = max(1, int(math.ceil(T * umax / (dx * options.rough_cells_per_step))))
    else:
        n = max(4, int(math.ceil(T * kin.mesh_frequency_hz * SMOOTH_STEPS_PER_PERIOD)))
    return t0 + np.linspace(0.0, T, n + 1)


def _travel(u, t):
    """int u dt from t[0] (trapezoid)."""
    return np.concatenate([[0.0], np.cumsum(0.5 * (u[1:] + u[:-1]) * np.diff(t))])


def options_key(options: EHLOptions) -> tuple:
    """The EHLOptions fields that choose an EngagementDiscretization (its options_key)."""
    return (options.grid_points, options.max_dx_m, options.steps_per_engagement, options.rough_cells_per_step)


def _discretization_fits(d: EngagementDiscretization | None, kin: PairKinematics, rough: bool, amax: float,
                         options: EHLOptions) -> tuple[bool, str]:
    """(True, "") if the previous feedback's grid and time steps serve this engagement, else (False, why)."""
    if d is None or not rough:
        # smooth: the step count depends only on the time span and dx moves continuously with amax,
        # so a fresh choice is a continuous map (and the engagement stays a function of its inputs
        # alone, as a restarted ROS EHL node without the previous feedback computes it)
        return False, ""
    t0, t1 = float(kin.time_s[0]), float(kin.time_s[-1])
    if not d.rough or d.options_key != options_key(options):
        return False, "other roughness or EHL options"
    if abs(t0 - d.t_start_s) > 1e-9 * abs(t1) or abs(t1 - d.t_end_s) > 1e-9 * abs(t1):
        return False, "another engagement time span"
    if not (d.amax_m / (1.0 + DISCRETIZATION_MARGIN) <= amax <= d.amax_m * (1.0 + DISCRETIZATION_MARGIN)):
        return False, f"amax {amax:.4g} m against {d.amax_m:.4g} m"
    dx = 4.0 * d.amax_m / (d.grid_points - 1)
    umax = float(max(np.abs(kin.u1_m_s).max(), np.abs(kin.u2_m_s).max()))
    travel = umax * (t1 - t0) / d.steps / dx
    if travel > options.rough_cells_per_step * (1.0 + DISCRETIZATION_MARGIN):
        return False, f"the roughness would move {travel:.3f} cells a step"
    return True, ""


def _ramp_roughness(solver, p, h0, F, w, req, u1, u2, rough, dt, where):
    """Fade the roughness in over ROUGH_RAMP pseudo-steps of dt. A failing pseudo-step is reached by
    2, 4, ... substeps, and then its own equations are solved from their end, as in a split time step:
    the ramp's result does not depend on which pseudo-steps needed a split (the substeps' finer
    squeeze discretisation had changed the first steps' Fs by up to 14 % at N = 1024, Rq 0.66 um)."""
    for j in range(1, ROUGH_RAMP + 1):
        lo, hi = (j - 1) / ROUGH_RAMP, j / ROUGH_RAMP
        label = where + f" (roughness ramp to {hi:.3f})"
        for depth in range(MAX_SPLIT + 1):
            nsub = 2**depth
            try:
                pp, hh, FF = p, h0, F
                for i in range(1, nsub + 1):
                    a = lo + (hi - lo) * i / nsub
                    st = _Step(w, req, u1, u2, rough * a, nsub / dt, FF.carry)
                    pp, hh, FF, *_ = solver.solve(pp, hh, st, label + (f" (substep {i}/{nsub})" if nsub > 1 else ""),
                                                  cav=FF.cav, theta=FF.theta)
                break
            except ConvergenceError:
                solver.lu = None
                if depth == MAX_SPLIT:
                    raise
        if nsub > 1 and POLISH_SPLITS:
            try:
                st = _Step(w, req, u1, u2, rough * hi, 1.0 / dt, F.carry)
                pp, hh, FF, *_ = solver.solve(pp, hh, st, label + " (after split)", cav=FF.cav, theta=FF.theta)
            except ConvergenceError:
                solver.lu = None     # keep the substeps' solution
        p, h0, F = pp, hh, FF
    return p, h0, F


def solve_engagement(kin: PairKinematics, lub: LubricantState, roughness: Roughness, gear: GearPair,
                     options: EHLOptions, snapshots: int = 0, progress=None, warm_start: EngagementStates | None = None,
                     keep_states: bool = False, discretization: EngagementDiscretization | None = None) -> EngagementResult:
    """One transient engagement from SAP to tip (see the module doc for the scheme).

    snapshots: number of time steps (evenly spaced) at which p(x), h(x) are kept.
    progress: optional callable(step, n_steps) called after each step.
    keep_states: return every step's solution (result.states; Fischer-Burmeister only).
    warm_start: the states of an engagement on the same time steps and grid (the previous Eq. 12
    feedback): each step's Newton starts there first, then, if it does not converge in
    its budget (_Solver._warm_budget: WARM_MAX_NEWTON, or the mean of the cold steps), as without it. Only the first guess changes, not the equations;
    states of another shape are ignored.
    discretization: the previous feedback's (result.discretization): a rough engagement keeps its grid
    and time steps while its amax and max |u| dt / dx stay within DISCRETIZATION_MARGIN of what they
    allow and the options are the same (else chosen afresh, and said so in notes)."""
    t_start = time.perf_counter()
    if snapshots < 0:
        raise InputError("snapshots", snapshots, ">= 0")
    face = kin.face_width_m
    ep = hertz.effective_modulus(gear.youngs_modulus_pa, gear.poisson_ratio)
    wk = kin.load_n / face
    reqk = hertz.equivalent_radius(kin.r1_m, kin.r2_m)
    urk = 0.5 * (kin.u1_m_s + kin.u2_m_s)
    if np.any(urk <= 0):
        raise InputError("u1_m_s/u2_m_s", float(urk.min()), "rolling speed (u1 + u2)/2 > 0 m/s along the engagement")
    ak = hertz.half_width(wk, reqk, ep)
    amax = float(ak.max())
    notes = []
    is_rough = roughness.kind != "smooth" and not (roughness.kind == "synthetic" and roughness.rq_m <= 0)
    n = options.grid_points
    if amax <= 0:
        amax = 1e-4  # nothing to solve: all steps are out of contact
    if is_rough:
        need = int(math.ceil(4.0 * amax / options.max_dx_m)) + 1
        if need > n:
            notes.append(f"grid_points raised from {n} to {need} so that dx <= max_dx_m = {options.max_dx_m:g} m")
            n = need
    kept, why = _discretization_fits(discretization, kin, is_rough, amax, options)
    if kept:
        amax, n = discretization.amax_m, discretization.grid_points
        notes[:] = [f"grid and time steps of the previous feedback kept (amax {amax:.6g} m, {n} nodes, "
                    f"{discretization.steps} steps)"]
    elif why:
        notes.append(f"grid and time steps chosen afresh: {why}")
    grid = Grid(amax, n, ep)
    lb = _Lub.of(lub)
    if is_rough and grid.dx > ROUGH_CONVERGED_DX_M * (1.0 + 1e-9):
        notes.append(f"rough surfaces at dx = {grid.dx * 1e6:.3g} um: Fs and the asperity load fraction may be "
                     f"{ROUGH_RESOLUTION_MARK} above dx = {ROUGH_CONVERGED_DX_M * 1e6:g} um (measured at dx 1 um: Rq 0.66 um Fs "
                     "1.7-7.4x its converged value, coupled Fbx rms up to 1.33x; see ROUGH_CONVERGED_DX_M and "
                     "docs/performance.md); set ehl.max_dx_m to refine")
    complementarity = options.complementarity
    if complementarity == "auto":
        complementarity = "fischer_burmeister" if is_rough else "active_set"
    t = _time_grid(kin, grid.dx, is_rough, options, discretization.steps if kept else None)
    nt = t.shape[0]
    dt = float(t[1] - t[0])
    tk = kin.time_s
    W = np.interp(t, tk, wk)
    R1 = np.interp(t, tk, kin.r1_m)
    R2 = np.interp(t, tk, kin.r2_m)
    U1 = np.interp(t, tk, kin.u1_m_s)
    U2 = np.interp(t, tk, kin.u2_m_s)
    U1k = np.interp(t, tk, kin.u1_kinematic_m_s)
    U2k = np.interp(t, tk, kin.u2_kinematic_m_s)
    REQ = R1 * R2 / (R1 + R2)
    # surface travel X_j(t) = int u_j dt (trapezoid)
    X1 = _travel(U1, t)
    X2 = _travel(U2, t)
    # The material under x at t is xi = x - x_left + off_j - X_j(t): anchored at the start of contact
    # (the SAP's material) by the nominal travel, which the dynamics does not change, so a feedback's
    # vibration moves the roughness only by its own displacement (anchored at the end, as before, the
    # whole pattern shifted with the engagement's total travel)
    off1 = max(_travel(U1k, t)[-1] * (1.0 + TRAVEL_MARGIN), 0.0) + 2.0 * grid.dx
    off2 = max(_travel(U2k, t)[-1] * (1.0 + TRAVEL_MARGIN), 0.0) + 2.0 * grid.dx
    if is_rough and (X1.max() > off1 or X2.max() > off2):
        notes.append("surface travel exceeds the nominal travel by more than TRAVEL_MARGIN: roughness re-anchored")
        off1, off2 = max(off1, X1.max() + 2.0 * grid.dx), max(off2, X2.max() + 2.0 * grid.dx)
    profiles = None
    if is_rough:
        length = (grid.x[-1] - grid.x[0]) + max(off1, off2) + 4 * grid.dx
        profiles = surface_profiles(roughness, length, grid.dx)
    x_rel = grid.x - grid.x[0]

    def rough_at(x1, x2):
        if profiles is None:
            return np.zeros(grid.n)
        # surface j's material point under x after travelling X_j: xi = x - x_left - X_j + off_j >= 0
        return profiles[0].at(x_rel - x1 + off1) + profiles[1].at(x_rel - x2 + off2)

    def full_step(k, m_prev, m_prev2):
        """The unsplit step k - 1 -> k (BDF2 squeeze when two previous steps exist)."""
        # JFO (Fischer-Burmeister): backward Euler, which keeps the fill fraction >= 0 (a node's new
        # mass is a convex combination of its old mass and the inflow); BDF2 is not positivity
        # preserving and gave negative masses where a node closes to an asperity contact in a step
        if m_prev2 is not None and BDF2 and complementarity != "fischer_burmeister":
            idt, mh = 1.5 / dt, (4.0 * m_prev - m_prev2) / 3.0
        else:
            idt, mh = 1.0 / dt, m_prev
        return _Step(W[k], REQ[k], U1[k], U2[k], rough_at(X1[k], X2[k]), idt, mh)

    def advance(k, p, h0, m_prev, cav, theta, m_prev2=None, guess=None):
        """From the solved step k - 1 to step k; on failure the step is split (2, 4, ... substeps).
        Squeeze term: BDF2 when the two previous steps exist (m_prev2), backward Euler otherwise;
        BDF2 (3 m^n - 4 m^(n-1) + m^(n-2)) / (2 dt) is written as (m^n - m_hist) * 1.5 / dt."""
        where = f"time step {k} (t = {t[k]:.6e} s)"
        err = None
        # the semi-smooth iteration is path-dependent at asperity contacts: a step that fails with
        # every split is retried with the other linear solver (a different path to the same equations)
        home = solver.krylov_newton
        travel = 0.5 * (X1[k] - X1[k - 1] + X2[k] - X2[k - 1]) / grid.dx     # mean surface travel, in nodes
        for krylov in (home, not home):
            for depth in range(MAX_SPLIT + 1):
                nsub = 2**depth
                try:
                    pp, hh, mm, cc, tt = p, h0, m_prev, cav, theta
                    its_tot = 0
                    for j in range(1, nsub + 1):
                        a = j / nsub
                        st = full_step(k, m_prev, m_prev2) if nsub == 1 else _Step(
                            W[k - 1] + a * (W[k] - W[k - 1]), REQ[k - 1] + a * (REQ[k] - REQ[k - 1]),
                            U1[k - 1] + a * (U1[k] - U1[k - 1]), U2[k - 1] + a * (U2[k] - U2[k - 1]),
                            rough_at(X1[k - 1] + a * (X1[k] - X1[k - 1]), X2[k - 1] + a * (X2[k] - X2[k - 1])),
                            nsub / dt, mm)   # substeps: backward Euler
                        wh = where if nsub == 1 else where + f" (substep {j}/{nsub})"
                        pp, hh, F, its, res, eload = solver.solve(pp, hh, st, wh, cav=cc, krylov=krylov, theta=tt,
                                                                  travel_nodes=travel / nsub,
                                                                  guess=guess if nsub == 1 else None)
                        mm, cc, tt = F.carry, F.cav, F.theta
                        its_tot += its
                    if nsub > 1 and POLISH_SPLITS:
                        # the substeps are a continuation path: solve the step's own (unsplit,
                        # BDF2) equations from their end, so that whether a step needed a split
                        # does not change its result (a split changes the squeeze scheme: the
                        # rough EHL map jumped by 23 % in Fs for a 1e-8 load change)
                        try:
                            st1 = full_step(k, m_prev, m_prev2)
                            pq, hq, Fq, itq, _, elq = solver.solve(pp, hh, st1, where + " (after split)", cav=cc,
                                                                     krylov=krylov, theta=tt)
                            pp, hh, F, st, eload = pq, hq, Fq, st1, elq
                            its_tot += itq
                            polished.append(k)
                        except ConvergenceError:
                            solver.lu = None     # keep the split solution (first-order squeeze)
                    if krylov != home:
                        switched.append(k)
                    return pp, hh, F, st, its_tot, eload, depth
                except ConvergenceError as exc:
                    err = exc
                    solver.lu = None
        if complementarity == "fischer_burmeister":
            # last resort: this one step by the active set (other cavitation/contact model; noted)
            try:
                st = full_step(k, m_prev, None)
                pp, hh, F, its, res, eload = solver.solve(p, h0, st, where + " (active set fallback)",
                                                          cav=np.asarray(p) <= 0.0, method="active_set")
                fallback.append(k)
                return pp, hh, F, st, its, eload, MAX_SPLIT + 1
            except ConvergenceError:
                solver.lu = None
        raise ConvergenceError(err.where, err.residual, err.detail + "; every split failed with both linear solvers")

    switched: list[int] = []     # steps solved by the other linear solver (advance)
    fallback: list[int] = []     # Fischer-Burmeister steps that only the active set solved (advance)
    polished: list[int] = []     # split steps whose unsplit equations were then solved (advance)
    wmax = float(W.max())
    contact_on = W > NO_CONTACT_LOAD_FRACTION * wmax if wmax > 0 else np.zeros(nt, bool)
    out = {k: np.zeros(nt) for k in ("cm", "fs", "fr", "f1", "f2", "power", "ale", "lbe")}
    hmin = np.full(nt, np.nan)
    hcen = np.full(nt, np.nan)
    pmax = np.zeros(nt)
    iters = np.zeros(nt, dtype=int)
    splits = np.zeros(nt, dtype=int)
    cav = theta = None
    snap_idx = np.unique(np.linspace(0, nt - 1, snapshots).round().astype(int)) if snapshots > 0 else np.zeros(0, int)
    snap_p, snap_h = [], []
    ph_ref = float(hertz.max_pressure(max(wmax, 1e-9), float(REQ.max()), ep))
    solver = _Solver(grid, lb, ph_ref, amax * amax / float(REQ.max()), options.linear_solver, complementarity)
    p = None
    h0 = 0.0
    m_prev = m_prev2 = None
    fb = complementarity == "fischer_burmeister"
    if warm_start is not None and (not fb or warm_start.p_pa.shape != (nt, grid.n)):
        warm_start = None
    keep = None
    if keep_states and fb:
        keep = EngagementStates(np.zeros((nt, grid.n), np.float32), np.ones((nt, grid.n), np.float32),
                                np.zeros(nt), np.zeros(nt, bool), np.zeros(nt))
    warm_steps = 0
    for k in range(nt):
        where = f"time step {k} (t = {t[k]:.6e} s)"
        if not contact_on[k]:
            p, m_prev, cav, theta, m_prev2 = None, None, None, None, None
            if k in snap_idx:
                snap_p.append(np.zeros(grid.n))
                snap_h.append(np.full(grid.n, np.nan))
            if progress is not None:
                progress(k + 1, nt)
            continue
        rough = rough_at(X1[k], X2[k])
        if p is None:
            # start: steady smooth solution, then the roughness faded in over ROUGH_RAMP pseudo-steps
            p0, h00, _ = _initial_guess(grid, W[k], REQ[k], 0.5 * (U1[k] + U2[k]), lub)
            st = _Step(W[k], REQ[k], U1[k], U2[k], np.zeros(grid.n), 0.0, None)
            solver.lu = None
            p, h0, F, its, res, eload = solver.solve(p0, h00, st, where + " (steady start)", MAX_NEWTON_START, MAX_NEWTON_START - 40)
            if profiles is not None:
                p, h0, F = _ramp_roughness(solver, p, h0, F, W[k], REQ[k], U1[k], U2[k], rough, dt, where)
        else:
            guess = None
            # a step whose load moved more than WARM_LOAD_CHANGE starts as usual (measured, reduced grid,
            # 3000 Hz Rq 0.66 um: after the first feedback the loads move ~1 %, and the failed warm
            # tries made the second engagement 31 s against the cold 22 s)
            if warm_start is not None and warm_start.solved[k] and \
                    abs(W[k] - warm_start.load_n_per_m[k]) <= WARM_LOAD_CHANGE * W[k]:
                guess = (warm_start.p_pa[k].astype(float), float(warm_start.h0_m[k]), warm_start.theta[k].astype(float))
            p, h0, F, st, its, eload, depth = advance(k, p, h0, m_prev, cav, theta, m_prev2, guess)
            splits[k] = depth
            warm_steps += solver.warm_used
        if keep is not None and F.theta is not None:
            keep.p_pa[k], keep.theta[k], keep.h0_m[k], keep.solved[k] = p, F.theta, h0, True
            keep.load_n_per_m[k] = W[k]
        # BDF2 history only across steps that solved their own BDF2 equations (not after the start or
        # a split step that kept its substeps' backward-Euler solution)
        regular = splits[k] == 0 or (polished and polished[-1] == k)
        m_prev2 = m_prev if (m_prev is not None and regular and k > 0 and contact_on[k - 1]) else None
        m_prev, cav, theta = F.carry, F.cav, F.theta
        iters[k] = its
        cm, fs, fr, f1, f2, pw = _forces(p, F, st, U1k[k], U2k[k], grid, lb, face, options.friction_form)
        out["cm"][k], out["fs"][k], out["fr"][k], out["f1"][k], out["f2"][k], out["power"][k] = cm, fs, fr, f1, f2, pw
        tot = p.sum()
        # asperity share of the load: contact nodes (active set) or the closed part 1 - openness (FB)
        closed = F.contact if F.open is None else 1.0 - _film_weight(F)
        out["ale"][k] = np.sum(closed * p) / tot if tot > 0 else 0.0
        out["lbe"][k] = eload
        press = p > 0
        hmin[k] = F.h[press].min() if press.any() else np.nan
        hcen[k] = float(np.interp(0.0, grid.x, F.h))
        pmax[k] = p.max()
        if k in snap_idx:
            snap_p.append(p.copy())
            snap_h.append(F.h.copy())
        if progress is not None:
            progress(k + 1, nt)
    n_split = int((splits > 0).sum()) if splits is not None else 0
    if n_split > len(polished):
        notes.append(f"{n_split - len(polished)} of {n_split} split time steps keep the substeps' backward-Euler "
                     "solution (their unsplit equations did not converge from it)")
    if fallback:
        notes.append(f"{len(fallback)} time steps (first: {fallback[0]}) failed with the Fischer-Burmeister "
                     "complementarity and every split, and were solved with the active set")
    if switched:
        notes.append(f"{len(switched)} time steps (first: {switched[0]}) failed with every split of the "
                     f"{'Krylov' if solver.krylov_newton else 'dense'} linear solver and were solved with the other")
    if solver.n_warm_fail or solver.n_predict_retry:
        notes.append(f"first guesses that failed (the step solved from the next start): {solver.n_warm_fail} "
                     f"warm-start, {solver.n_predict_retry} transported")
    s = kin.engagement_position[0] + (t - t[0]) * kin.mesh_frequency_hz
    return EngagementResult(
        time_s=t, engagement_position=s, sliding_friction_n=out["fs"], rolling_friction_n=out["fr"],
        mesh_damping_ns_per_m=out["cm"], f1_n=out["f1"], f2_n=out["f2"], h_min_m=hmin, h_central_m=hcen,
        p_max_pa=pmax, asperity_load_fraction=out["ale"], load_balance_error=out["lbe"], in_contact=contact_on,
        friction_form=options.friction_form, grid_points=grid.n, dx_m=grid.dx, dt_s=dt, newton_iterations=iters,
        x_m=grid.x.copy(), snapshot_steps=snap_idx,
        snapshot_p_pa=np.array(snap_p) if snap_p else np.zeros((0, grid.n)),
        snapshot_h_m=np.array(snap_h) if snap_h else np.zeros((0, grid.n)),
        friction_power_w=out["power"], step_splits=splits, notes=tuple(notes), elapsed_s=time.perf_counter() - t_start,
        factorizations=solver.n_factor, complementarity=complementarity, states=keep, warm_steps=warm_steps,
        discretization=EngagementDiscretization(amax, grid.n, nt - 1, float(t[0]), float(t[-1]), is_rough,
                                                options_key(options)))


# ----------------------------------------------------------------------------------------------
# a stand-in engagement for tests and benchmarks (not the dynamics' output)

def example_kinematics(mesh_frequency_hz: float = 3000.0, torque_nm: float = 340.0, points: int = 401,
                       gear: GearPair | None = None, contact_ratio: float = 1.7547,
                       r1_sap_m: float = 17.88e-3, r1_tip_m: float = 33.42e-3, loa_m: float = 51.303e-3,
                       start_fraction: float = 0.2, window: tuple[float, float] | None = None) -> PairKinematics:
    """Quasi-static engagement of the paper's pair: R1 linear from SAP to tip, R2 = B1B2 - R1,
    u_j = R_j w_j (w1 = w2 = 2 pi fm / 50), and a trapezoid load shape: the pair's share rises
    from start_fraction * W to W/2 over the first 0.1 mesh period, W in single-tooth contact
    (1 - (CR - 1) wide, centred), W/2 in double contact, falling back at the tip; W = T1 / rb.
    window = (s0, s1) keeps only that part of the engagement (short runs for tests)."""
    g = gear or GearPair()
    rb = 0.5 * g.module_m * g.teeth_pinion * math.cos(math.radians(g.pressure_angle_deg))
    wtot = torque_nm / rb
    s = np.linspace(0.0, contact_ratio, points) if window is None else np.linspace(window[0], window[1], points)
    r1 = r1_sap_m + (r1_tip_m - r1_sap_m) * s / contact_ratio
    r2 = loa_m - r1
    w1 = 2 * math.pi * mesh_frequency_hz / g.teeth_pinion
    w2 = w1 * g.teeth_pinion / g.teeth_gear
    u1, u2 = r1 * w1, r2 * w2
    c = contact_ratio - 1.0
    knots = [0.0, 0.1, c - 0.02, c + 0.02, 1.0 - 0.02, 1.0 + 0.02, contact_ratio - 0.1, contact_ratio]
    vals = [start_fraction, 0.5, 0.5, 1.0, 1.0, 0.5, 0.5, start_fraction]
    load = wtot * np.interp(s, knots, vals)
    return PairKinematics(s, mesh_frequency_hz, load, r1, r2, u1, u2, u1.copy(), u2.copy(), g.face_width_m)
