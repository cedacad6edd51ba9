"""One transient engagement of a tooth pair from SAP to tip: the grid and time steps, the moving
roughness, the steady start and roughness ramp, the time march with split and fallback steps, and
the per-step friction sums (docs/ehl.md, "Time stepping" and "Friction")."""
from __future__ import annotations

import math
import time

import numpy as np

from .. import hertz
from ..config import EHLOptions, GearPair, LubricantState, Roughness
from ..errors import ConvergenceError, InputError
from ..exchange import PairKinematics
from ..roughness import composite_at, surface_profiles
from .discretization import (NO_CONTACT_LOAD_FRACTION, ROUGH_CONVERGED_DX_M, TRAVEL_MARGIN, discretization_fits,
                             options_key, time_grid, travel)
from .fields import Lub, Step
from .grid import Grid
from .results import EngagementDiscretization, EngagementResult, EngagementStates, step_outputs
from .solver import StepSolver
from .steady import initial_guess
from .tuning import DEFAULT_TUNING, EHLTuning


def solve_engagement(kin: PairKinematics, lub: LubricantState, roughness: Roughness, gear: GearPair,
                     options: EHLOptions, snapshots: int = 0, progress=None, warm_start: EngagementStates | None = None,
                     keep_states: bool = False, discretization: EngagementDiscretization | None = None,
                     tuning: EHLTuning | None = None, step_solver: type[StepSolver] = StepSolver) -> EngagementResult:
    """One transient engagement from SAP to tip (docs/ehl.md).

    snapshots: number of time steps (evenly spaced) at which p(x), h(x) are kept.
    progress: optional callable(step, n_steps) called after each step.
    keep_states: return every step's solution (result.states; Fischer-Burmeister only).
    warm_start: the states of an engagement on the same time steps and grid (the previous Eq. 12
    feedback): each step's Newton starts there first, then, if it does not converge in its budget,
    as without it. Only the first guess changes, not the equations; states of another shape are ignored.
    discretization: the previous feedback's (result.discretization): a rough engagement keeps its grid
    and time steps while its amax and max |u| dt / dx stay within DISCRETIZATION_MARGIN of what they
    allow and the options are the same (else chosen afresh, and said so in notes).
    tuning: solver tuning (EHLTuning); the results do not depend on it beyond the Newton tolerance.
    step_solver: the Newton solver class (a subclass may observe or fail steps on purpose: tests)."""
    if snapshots < 0:
        raise InputError("snapshots", snapshots, ">= 0")
    return _Engagement(kin, lub, roughness, gear, options, tuning or DEFAULT_TUNING, discretization).run(
        snapshots, progress, warm_start, keep_states, step_solver)


# the step solver's counters that an engagement reports in its notes, and what each counts
COUNTED_NOTES = (
    ("n_gmres_short", "Newton steps taken with GMRES short of its tolerance (distributive; a step converges only "
                      "after a step whose GMRES converged)"),
    ("n_globalisation_fallback", "time steps solved only with the distributive kernel's fallback globalisations "
                                 "(exact steps with nonmonotone acceptance, or deeper backtracking)"),
    ("n_steady_direct", "steady starts by the direct solver (the distributive kernel's GMRES did not converge there)"),
)


class _Engagement:
    """The set-up of one engagement (grid, time steps, interpolated inputs, roughness placement) and
    its time march."""

    def __init__(self, kin, lub, roughness, gear, options, tuning, discretization):
        self.t_start = time.perf_counter()
        self.kin, self.lub, self.options, self.tuning = kin, lub, options, tuning
        self.face = face = kin.face_width_m
        self.ep = ep = hertz.effective_modulus(gear.youngs_modulus_pa, gear.poisson_ratio)
        wk = kin.load_n / face
        reqk = hertz.equivalent_radius(kin.r1_m, kin.r2_m)
        urk = 0.5 * (kin.u1_m_s + kin.u2_m_s)
        if np.any(urk <= 0):
            raise InputError("u1_m_s/u2_m_s", float(urk.min()), "rolling speed (u1 + u2)/2 > 0 m/s along the engagement")
        amax = float(hertz.half_width(wk, reqk, ep).max())
        self.notes = notes = []
        self.is_rough = is_rough = roughness.kind != "smooth" and not (roughness.kind == "synthetic" and roughness.rq_m <= 0)
        n = options.grid_points
        if amax <= 0:
            amax = 1e-4  # nothing to solve: all steps are out of contact
        if is_rough:
            need = int(math.ceil(4.0 * amax / options.max_dx_m)) + 1
            if need > n:
                notes.append(f"grid_points raised from {n} to {need} so that dx <= max_dx_m = {options.max_dx_m:g} m")
                n = need
        kept, why = discretization_fits(discretization, kin, is_rough, amax, options)
        if kept:
            amax, n = discretization.amax_m, discretization.grid_points
            notes[:] = [f"grid and time steps of the previous feedback kept (amax {amax:.6g} m, {n} nodes, "
                        f"{discretization.steps} steps)"]
        elif why:
            notes.append(f"grid and time steps chosen afresh: {why}")
        self.amax = amax
        self.grid = grid = Grid(amax, n, ep)
        self.lb = Lub.of(lub)
        self.grid_converged = not (is_rough and grid.dx > ROUGH_CONVERGED_DX_M * (1.0 + 1e-9))
        if not self.grid_converged:
            notes.append(f"rough surfaces at dx = {grid.dx * 1e6:.3g} um: Fs and the asperity load fraction are not "
                         f"grid-converged above dx = {ROUGH_CONVERGED_DX_M * 1e6:g} um; set ehl.max_dx_m to refine")
        c = options.complementarity
        self.complementarity = ("fischer_burmeister" if is_rough else "active_set") if c == "auto" else c
        self.t = t = time_grid(kin, grid.dx, is_rough, options, discretization.steps if kept else None)
        self.dt = float(t[1] - t[0])
        tk = kin.time_s
        self.W = np.interp(t, tk, wk)
        R1 = np.interp(t, tk, kin.r1_m)
        R2 = np.interp(t, tk, kin.r2_m)
        self.U1 = np.interp(t, tk, kin.u1_m_s)
        self.U2 = np.interp(t, tk, kin.u2_m_s)
        self.U1k = np.interp(t, tk, kin.u1_kinematic_m_s)
        self.U2k = np.interp(t, tk, kin.u2_kinematic_m_s)
        self.REQ = R1 * R2 / (R1 + R2)
        # surface travel X_j(t) = int u_j dt
        self.X1 = X1 = travel(self.U1, t)
        self.X2 = X2 = travel(self.U2, t)
        # The material under x at t is xi = x - x_left + off_j - X_j(t): anchored at the start of contact
        # (the SAP's material) by the nominal travel, which the dynamics does not change, so a feedback's
        # vibration moves the roughness only by its own displacement
        off1 = max(travel(self.U1k, t)[-1] * (1.0 + TRAVEL_MARGIN), 0.0) + 2.0 * grid.dx
        off2 = max(travel(self.U2k, t)[-1] * (1.0 + TRAVEL_MARGIN), 0.0) + 2.0 * grid.dx
        if is_rough and (X1.max() > off1 or X2.max() > off2):
            notes.append("surface travel exceeds the nominal travel by more than TRAVEL_MARGIN: roughness re-anchored")
            off1, off2 = max(off1, X1.max() + 2.0 * grid.dx), max(off2, X2.max() + 2.0 * grid.dx)
        self.off1, self.off2 = off1, off2
        self.profiles = None
        if is_rough:
            length = (grid.x[-1] - grid.x[0]) + max(off1, off2) + 4 * grid.dx
            self.profiles = surface_profiles(roughness, length, grid.dx)
        self.x_rel = grid.x - grid.x[0]
        self.switched: list[int] = []     # steps solved by the other linear solver (advance)
        self.fallback: list[int] = []     # Fischer-Burmeister steps that only the active set solved (advance)
        self.polished: list[int] = []     # split steps whose unsplit equations were then solved (advance)

    def rough_at(self, x1, x2):
        """S1 + S2 on the grid after the surfaces travelled x1, x2."""
        if self.profiles is None:
            return np.zeros(self.grid.n)
        # surface j's material point under x after travelling X_j: xi = x - x_left - X_j + off_j >= 0
        a, b = self.profiles
        return composite_at(a.z_m, a.xi0_m, a.spacing_m, float(x1), self.off1, b.z_m, b.xi0_m, b.spacing_m,
                            float(x2), self.off2, self.x_rel)

    def full_step(self, k, m_prev, m_prev2):
        """The unsplit step k - 1 -> k (BDF2 squeeze when two previous steps exist)."""
        # JFO (Fischer-Burmeister): backward Euler, which keeps the fill fraction >= 0 (a node's new
        # mass is a convex combination of its old mass and the inflow); BDF2 is not positivity
        # preserving and gave negative masses where a node closes to an asperity contact in a step
        # BDF2 (3 m^n - 4 m^(n-1) + m^(n-2)) / (2 dt) is written as (m^n - m_hist) * 1.5 / dt
        dt = self.dt
        if m_prev2 is not None and self.complementarity != "fischer_burmeister":
            idt, mh = 1.5 / dt, (4.0 * m_prev - m_prev2) / 3.0
        else:
            idt, mh = 1.0 / dt, m_prev
        return Step(self.W[k], self.REQ[k], self.U1[k], self.U2[k], self.rough_at(self.X1[k], self.X2[k]), idt, mh)

    def sub_step(self, k, a, nsub, m):
        """Substep inputs at the fraction a of step k - 1 -> k (backward Euler over dt / nsub)."""
        W, REQ, U1, U2, X1, X2 = self.W, self.REQ, self.U1, self.U2, self.X1, self.X2
        return Step(W[k - 1] + a * (W[k] - W[k - 1]), REQ[k - 1] + a * (REQ[k] - REQ[k - 1]),
                    U1[k - 1] + a * (U1[k] - U1[k - 1]), U2[k - 1] + a * (U2[k] - U2[k - 1]),
                    self.rough_at(X1[k - 1] + a * (X1[k] - X1[k - 1]), X2[k - 1] + a * (X2[k] - X2[k - 1])),
                    nsub / self.dt, m)

    def advance(self, solver, k, p, h0, m_prev, cav, theta, m_prev2=None, guess=None):
        """From the solved step k - 1 to step k; on failure the step is split (2, 4, ... substeps)."""
        t, tu = self.t, self.tuning
        where = f"time step {k} (t = {t[k]:.6e} s)"
        err = None
        # the semi-smooth iteration is path-dependent at asperity contacts: a step that fails with
        # every split is retried with the other linear solver (a different path to the same equations)
        home = solver.krylov_newton
        moved = 0.5 * (self.X1[k] - self.X1[k - 1] + self.X2[k] - self.X2[k - 1]) / self.grid.dx   # in nodes
        for krylov in (home, not home):
            for depth in range(tu.max_split + 1):
                nsub = 2**depth
                try:
                    pp, hh, mm, cc, tt = p, h0, m_prev, cav, theta
                    its_tot = 0
                    for j in range(1, nsub + 1):
                        st = self.full_step(k, m_prev, m_prev2) if nsub == 1 else self.sub_step(k, j / nsub, nsub, mm)
                        wh = where if nsub == 1 else where + f" (substep {j}/{nsub})"
                        pp, hh, F, its, res, eload = solver.solve(pp, hh, st, wh, cav=cc, krylov=krylov, theta=tt,
                                                                  travel_nodes=moved / nsub,
                                                                  guess=guess if nsub == 1 else None)
                        mm, cc, tt = F.carry, F.cav, F.theta
                        its_tot += its
                    if nsub > 1 and tu.polish_splits:
                        # the substeps are a continuation path: solve the step's own (unsplit) equations
                        # from their end, so that whether a step needed a split does not change its result
                        try:
                            st1 = self.full_step(k, m_prev, m_prev2)
                            pq, hq, Fq, itq, _, elq = solver.solve(pp, hh, st1, where + " (after split)", cav=cc,
                                                                     krylov=krylov, theta=tt)
                            pp, hh, F, st, eload = pq, hq, Fq, st1, elq
                            its_tot += itq
                            self.polished.append(k)
                        except ConvergenceError:
                            solver.reset_factorization()     # keep the split solution (first-order squeeze)
                    if krylov != home:
                        self.switched.append(k)
                    return pp, hh, F, st, its_tot, eload, depth
                except ConvergenceError as exc:
                    err = exc
                    solver.reset_factorization()
        if self.complementarity == "fischer_burmeister":
            # last resort: this one step by the active set (other cavitation/contact model; noted)
            try:
                st = self.full_step(k, m_prev, None)
                pp, hh, F, its, res, eload = solver.solve(p, h0, st, where + " (active set fallback)",
                                                          cav=np.asarray(p) <= 0.0, method="active_set")
                self.fallback.append(k)
                return pp, hh, F, st, its, eload, tu.max_split + 1
            except ConvergenceError:
                solver.reset_factorization()
        raise ConvergenceError(err.where, err.residual, err.detail + "; every split failed with both linear solvers")

    def ramp_roughness(self, solver, p, h0, F, k, rough):
        """Fade the roughness in over tuning.rough_ramp pseudo-steps of dt. A failing pseudo-step is
        reached by 2, 4, ... substeps, and then its own equations are solved from their end, as in a
        split time step: the ramp's result does not depend on which pseudo-steps needed a split."""
        tu, dt = self.tuning, self.dt
        w, req, u1, u2 = self.W[k], self.REQ[k], self.U1[k], self.U2[k]
        where = f"time step {k} (t = {self.t[k]:.6e} s)"
        for j in range(1, tu.rough_ramp + 1):
            lo, hi = (j - 1) / tu.rough_ramp, j / tu.rough_ramp
            label = where + f" (roughness ramp to {hi:.3f})"
            for depth in range(tu.max_split + 1):
                nsub = 2**depth
                try:
                    pp, hh, FF = p, h0, F
                    for i in range(1, nsub + 1):
                        a = lo + (hi - lo) * i / nsub
                        st = Step(w, req, u1, u2, rough * a, nsub / dt, FF.carry)
                        pp, hh, FF, *_ = solver.solve(pp, hh, st, label + (f" (substep {i}/{nsub})" if nsub > 1 else ""),
                                                      cav=FF.cav, theta=FF.theta)
                    break
                except ConvergenceError:
                    solver.reset_factorization()
                    if depth == tu.max_split:
                        raise
            if nsub > 1 and tu.polish_splits:
                try:
                    st = Step(w, req, u1, u2, rough * hi, 1.0 / dt, F.carry)
                    pp, hh, FF, *_ = solver.solve(pp, hh, st, label + " (after split)", cav=FF.cav, theta=FF.theta)
                except ConvergenceError:
                    solver.reset_factorization()     # keep the substeps' solution
            p, h0, F = pp, hh, FF
        return p, h0, F

    def run(self, snapshots, progress, warm_start, keep_states, step_solver=StepSolver) -> EngagementResult:
        grid, t, W, REQ, U1, U2, tu = self.grid, self.t, self.W, self.REQ, self.U1, self.U2, self.tuning
        nt = t.shape[0]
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
        snap_set = set(snap_idx.tolist())
        snap_p, snap_h = [], []
        ph_ref = float(hertz.max_pressure(max(wmax, 1e-9), float(REQ.max()), self.ep))
        solver = step_solver(grid, self.lb, ph_ref, self.amax * self.amax / float(REQ.max()), self.options.linear_solver,
                            self.complementarity, tu, open_width=self.options.contact_open_width)
        p = None
        h0 = 0.0
        m_prev = m_prev2 = None
        fb = self.complementarity == "fischer_burmeister"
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
                if k in snap_set:
                    snap_p.append(np.zeros(grid.n))
                    snap_h.append(np.full(grid.n, np.nan))
                if progress is not None:
                    progress(k + 1, nt)
                continue
            if p is None:
                # start: steady smooth solution, then the roughness faded in over tuning.rough_ramp pseudo-steps
                p0, h00, _ = initial_guess(grid, W[k], REQ[k], 0.5 * (U1[k] + U2[k]), self.lub)
                st = Step(W[k], REQ[k], U1[k], U2[k], np.zeros(grid.n), 0.0, None)
                solver.reset_factorization()
                p, h0, F, its, res, eload = solver.solve(p0, h00, st, where + " (steady start)", tu.max_newton_start,
                                                         tu.max_newton_start - 40)
                if self.profiles is not None:
                    p, h0, F = self.ramp_roughness(solver, p, h0, F, k, self.rough_at(self.X1[k], self.X2[k]))
            else:
                guess = None
                # a step whose load moved more than tuning.warm_load_change starts as usual (a failed
                # warm try costs more than it saves)
                if warm_start is not None and warm_start.solved[k] and \
                        abs(W[k] - warm_start.load_n_per_m[k]) <= tu.warm_load_change * W[k]:
                    guess = (warm_start.p_pa[k].astype(float), float(warm_start.h0_m[k]), warm_start.theta[k].astype(float))
                p, h0, F, st, its, eload, depth = self.advance(solver, k, p, h0, m_prev, cav, theta, m_prev2, guess)
                splits[k] = depth
                warm_steps += solver.warm_used
            if keep is not None and F.theta is not None:
                keep.p_pa[k], keep.theta[k], keep.h0_m[k], keep.solved[k] = p, F.theta, h0, True
                keep.load_n_per_m[k] = W[k]
            # BDF2 history only across steps that solved their own BDF2 equations (not after the start or
            # a split step that kept its substeps' backward-Euler solution)
            regular = splits[k] == 0 or (self.polished and self.polished[-1] == k)
            m_prev2 = m_prev if (m_prev is not None and regular and k > 0 and contact_on[k - 1]) else None
            m_prev, cav, theta = F.carry, F.cav, F.theta
            iters[k] = its
            # friction, the asperity load share (contact nodes, or the closed part 1 - film weight), h_min, p_max
            (out["cm"][k], out["fs"][k], out["fr"][k], out["f1"][k], out["f2"][k], out["power"][k], out["ale"][k],
             hmin[k], pmax[k]) = step_outputs(p, F, st, self.U1k[k], self.U2k[k], grid, self.lb, self.face,
                                              self.options.friction_form)
            out["lbe"][k] = eload
            hcen[k] = float(np.interp(0.0, grid.x, F.h))
            if k in snap_set:
                snap_p.append(p.copy())
                snap_h.append(F.h.copy())
            if progress is not None:
                progress(k + 1, nt)
        self._closing_notes(solver, splits)
        s = self.kin.engagement_position[0] + (t - t[0]) * self.kin.mesh_frequency_hz
        return EngagementResult(
            time_s=t, engagement_position=s, sliding_friction_n=out["fs"], rolling_friction_n=out["fr"],
            mesh_damping_ns_per_m=out["cm"], f1_n=out["f1"], f2_n=out["f2"], h_min_m=hmin, h_central_m=hcen,
            p_max_pa=pmax, asperity_load_fraction=out["ale"], load_balance_error=out["lbe"], in_contact=contact_on,
            friction_form=self.options.friction_form, grid_points=grid.n, dx_m=grid.dx, dt_s=self.dt,
            newton_iterations=iters, x_m=grid.x.copy(), snapshot_steps=snap_idx,
            snapshot_p_pa=np.array(snap_p) if snap_p else np.zeros((0, grid.n)),
            snapshot_h_m=np.array(snap_h) if snap_h else np.zeros((0, grid.n)),
            friction_power_w=out["power"], step_splits=splits, notes=tuple(self.notes),
            elapsed_s=time.perf_counter() - self.t_start, factorizations=solver.n_factor,
            complementarity=self.complementarity, states=keep, warm_steps=warm_steps,
            discretization=EngagementDiscretization(self.amax, grid.n, nt - 1, float(t[0]), float(t[-1]), self.is_rough,
                                                    options_key(self.options)),
            grid_converged=self.grid_converged)

    def _closing_notes(self, solver, splits):
        notes, polished = self.notes, self.polished
        n_split = int((splits > 0).sum())
        if n_split > len(polished):
            notes.append(f"{n_split - len(polished)} of {n_split} split time steps keep the substeps' backward-Euler "
                         "solution (their unsplit equations did not converge from it)")
        if self.fallback:
            notes.append(f"{len(self.fallback)} time steps (first: {self.fallback[0]}) failed with the "
                         "Fischer-Burmeister complementarity and every split, and were solved with the active set")
        if self.switched:
            notes.append(f"{len(self.switched)} time steps (first: {self.switched[0]}) failed with every split of the "
                         f"{'Krylov' if solver.krylov_newton else 'dense'} linear solver and were solved with the other")
        for counter, what in COUNTED_NOTES:
            count = getattr(solver, counter)
            if count:
                notes.append(f"{count} {what}")
        if solver.n_warm_fail or solver.n_predict_retry:
            notes.append(f"first guesses that failed (the step solved from the next start): {solver.n_warm_fail} "
                         f"warm-start, {solver.n_predict_retry} transported")
