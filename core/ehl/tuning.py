"""Solver tuning of the EHL time step: iteration limits, tolerances and switches (docs/ehl.md).

Not part of the model: the discrete equations and their roots do not depend on these, only how
fast (or whether) Newton reaches them. Passed into solve_engagement / solve_steady_smooth as
`tuning=EHLTuning(...)`; the defaults are what the benchmarks in docs/performance.md chose."""
from __future__ import annotations

from dataclasses import dataclass

from ..errors import InputError


@dataclass(frozen=True)
class EHLTuning:
    # Newton convergence (both complementarity formulations)
    tol_dp: float = 1e-7                 # max |dp| / p_H
    tol_load: float = 1e-7               # |dx sum p - w| / w
    max_step: float = 2.0                # step cap, in reference pressures p_H (asperity pressures reach several)
    # active set (smooth films)
    max_newton: int = 100
    max_newton_start: int = 400          # the steady start moves the cavitation boundary about a node an iteration
    freeze_after: int = 12               # iterations after which the cavitated set may only grow (no cycling)
    tol_cav: float = 1e-4                # a held node may want at most this many p_H
    max_releases: int = 6                # rounds of releasing wrongly held nodes before giving up
    line_search: int = 4                 # step halvings tried when the residual norm does not fall
    chord_rate: float = 0.5              # a reused LU is refreshed when a chord step contracts less than this
    woodbury_max: int = 24               # more changed rows than this: refactorise instead of a Woodbury update
    # Fischer-Burmeister (rough surfaces)
    fb_max_newton: int = 200
    fb_line_search: int = 8              # backtracking trials, the last taken whole
    fb_nonmonotone: int = 8              # a trial is accepted against the largest of the last this many merits
    fb_project_contact_fill: int = 30    # iterations in which a gap-branch node's fill fraction is held <= max(1, theta)
    fb_project_fill_bound: bool = True   # a pressure-branch node's trial fill fraction is held <= 1
    fb_predict: bool = True              # first guess: previous state carried with the surfaces, its gaps closed
    # ... moved on by the last step's change (fischer_burmeister.extrapolate; None: with linear_solver
    # "distributive" only, whose measurements chose it) ...
    fb_extrapolate: bool | None = None
    fb_extrapolate_fit: bool = True      # ... by the weight that fitted the last step best (else 1)
    fb_newton_kernel: bool = True        # small grids: the whole dense Newton iteration in one numba kernel
    fb_single_lu: bool = True            # "reuse": factorisations in single precision, GMRES on the exact system
    fb_eliminate_b1: float = 1e-12       # dense step: a node whose column is scaled by b1 below this is eliminated
    # linear solvers
    krylov_min_n: int = 300              # linear_solver "auto": above this many nodes an iterative solver
    krylov_band: int = 2                 # banded preconditioner half-width
    krylov_rtol: float = 1e-7            # GMRES relative residual near convergence ...
    # ... and while the Newton steps are large (1e-2 x the last step up to this), the active set: a
    # looser ceiling (1e-2) made Newton wander at the load transfers (split steps, dense fallbacks,
    # results 6e-4 off the dense LU's at N 1024) and cost 3x more (docs/performance.md)
    krylov_rtol_max: float = 1e-4
    fb_krylov_rtol_max: float = 1e-2     # the same ceiling for Fischer-Burmeister "krylov" and "reuse"
    krylov_max: int = 80                 # GMRES iterations (x krylov_restarts) before falling back to dense LU
    krylov_restarts: int = 3
    reuse_gmres_max: int = 20            # "reuse": GMRES iterations on a reused factorisation before a fresh LU
    reuse_refresh_its: int = 10          # ... and iterations above which it is refreshed at the next Newton step
    distributive_band: int = 4           # "distributive": preconditioner half-width in nodes (measured, N 1024: 2 104, 4 57, 6 76 GMRES its a step)
    # "distributive": GMRES forcing ceiling (1e-2 x the last step up to this). 1e-2 sent the semismooth
    # iteration astray on a coarse rough window (dx 2.9 um: no convergence in 200 iterations where the
    # dense LU takes 21); 1e-3 took 39, 1e-4 22
    distributive_rtol_max: float = 1e-4
    # "distributive": Newton iteration from which the line search accepts monotonically only (the
    # nonmonotone window let the iteration cycle near the start of active profile: measured, N 1024,
    # Rq 0.66 um, 3000 Hz, s = 0.15: 24.3 -> 11.5 Newton iterations a step, pitch 11.5 -> 10.7)
    distributive_monotone_from: int = 2
    # "distributive": converged once the contraction bounds the distance to the root below tol_dp
    # (distributive.fb_newton_krylov), instead of after one more step that shows it
    distributive_error_estimate: bool = True
    # "distributive": the last preconditioner serves the next Newton step near convergence
    # (distributive.REUSE_BELOW, REUSE_MAX); False: built every Newton step
    distributive_reuse_preconditioner: bool = True
    # time stepping
    max_split: int = 4                   # a failed step is retried as 2, 4, ..., 2**max_split substeps
    polish_splits: bool = True           # after a split, solve the unsplit step from the substeps' end
    rough_ramp: int = 10                 # pseudo-steps fading the roughness in at the start of contact
    warm_load_change: float = 2e-3       # a step warm-starts only if its load moved less than this since then
    warm_max_newton: int = 12            # Newton budget from a warm-start guess ...
    warm_max_newton_cap: int = 40        # ... or the mean of this engagement's cold steps, up to this many

    def __post_init__(self):
        for name, value in vars(self).items():
            if isinstance(value, bool) or value is None:
                continue
            if not (value > 0):
                raise InputError(f"tuning.{name}", value, "> 0")


DEFAULT_TUNING = EHLTuning()
