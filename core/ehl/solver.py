"""The Newton solver of one time step: the complementarity formulation and the linear solver,
chosen from one table, and the counters the results report."""
from __future__ import annotations

from .active_set import solve_active_set
from .fields import OPEN_WIDTH, Lub, Step
from .fischer_burmeister import solve_fb
from .grid import Grid
from .linear_dense import DenseLU
from .linear_krylov import BandedKrylov
from .linear_reuse import ReusedLU
from .tuning import DEFAULT_TUNING, EHLTuning

# ehl.linear_solver -> (direct solver class, iterative steps by banded Krylov)
LINEAR_SOLVERS = {
    "dense": (DenseLU, False),
    "krylov": (DenseLU, True),
    "reuse": (ReusedLU, False),
    "distributive": (ReusedLU, False),   # Fischer-Burmeister time steps by distributive.fb_newton_krylov
}


def choose_linear_solver(name: str, n: int, complementarity: str, tuning: EHLTuning) -> str:
    """linear_solver "auto": dense LU on small grids (the whole Newton iteration in one kernel); above
    tuning.krylov_min_n nodes the distributive Newton-Krylov kernel for Fischer-Burmeister (rough
    surfaces: 2.9-8x faster than the reused factorisation on the verification windows, the same
    roots) and banded Krylov for the active set (smooth films)."""
    if name == "distributive" and complementarity != "fischer_burmeister":
        name = "auto"                    # the active set (smooth films) keeps "auto"'s choice
    if name != "auto":
        return name
    if n <= tuning.krylov_min_n:
        return "dense"
    return "distributive" if complementarity == "fischer_burmeister" else "krylov"


class StepSolver:
    """Newton for one time step on a grid, with the solver state kept across steps (a reusable
    factorisation, the warm-start budget) and the counts an engagement reports."""

    def __init__(self, grid: Grid, lb: Lub, p_scale: float, h_scale: float, linear_solver: str = "auto",
                 complementarity: str = "active_set", tuning: EHLTuning = DEFAULT_TUNING,
                 open_width: float = OPEN_WIDTH):
        self.grid, self.lb, self.tuning = grid, lb, tuning
        self.open_width = open_width     # Fischer-Burmeister faces: openness 1 from (1 + open_width) h_c
        self.p_scale, self.h_scale = p_scale, h_scale
        self.complementarity = complementarity
        self.linear_solver = choose_linear_solver(linear_solver, grid.n, complementarity, tuning)
        direct, self.krylov_newton = LINEAR_SOLVERS[self.linear_solver]
        self.direct = direct(self)
        self.krylov = BandedKrylov(self)
        self.lu_reuse = self.linear_solver == "reuse"
        self.row_scale = None
        self.fb_history = None           # the last cold Fischer-Burmeister step (fischer_burmeister.extrapolate)
        self.last_step = 1.0
        self.warm_used = False
        self.n_warm_fail = 0             # warm-start guesses from which Newton did not converge
        self.cold_iterations = 0         # Newton iterations of the steps solved without a warm start ...
        self.cold_steps = 0              # ... and their number (the warm-start budget)
        self.n_predict_retry = 0         # steps solved from the plain start after the predicted one failed
        self.n_single_fail = 0           # single-precision factorisations whose GMRES did not converge
        self.n_gmres = 0
        self.n_fallback = 0              # Newton steps that GMRES failed and a dense LU solved
        self.n_gmres_short = 0           # distributive Newton steps taken with GMRES short of its tolerance
        self.n_globalisation_fallback = 0  # steps only distributive.FALLBACK_GLOBALISATIONS solved
        self.n_steady_direct = 0         # steady starts the distributive kernel gave up on (fischer_burmeister.fb_newton)
        self.n_factor = 0
        self.n_iter = 0
        self.n_fft = 0

    def reset_factorization(self):
        """Drop the reused factorisation (after a failed start: the next step factorises afresh)."""
        self.direct.reset()

    def solve(self, p, h0, st: Step, where: str, max_iter: int | None = None, freeze_after: int | None = None,
              cav=None, krylov: bool | None = None, method: str | None = None, theta=None,
              travel_nodes: float = 0.0, guess=None):
        """Newton for one step -> (p, h0, fields, iterations, last step, load error). krylov chooses
        the linear solver (None: the solver's own choice), method the complementarity (None: the
        solver's). "fischer_burmeister": cav is not used; theta, the fill fractions of the state p
        belongs to, is the first guess; travel_nodes, the rolling travel over the step in nodes, moves
        that guess with the surfaces; guess, a (p, h0, theta) tried first."""
        self.warm_used = False
        if (method or self.complementarity) == "fischer_burmeister":
            return solve_fb(self, p, h0, st, where, max_iter, krylov, theta, travel_nodes, guess)
        return solve_active_set(self, p, h0, st, where, max_iter, freeze_after, cav, krylov)
