"""Results of the EHL solver and the per-pair friction sums of Eq. 9-10 (docs/ehl.md, "Friction")."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exchange import PairLubrication
from .fields import CONTACT_FILM_M, Fields, Grid, Lub, Step
from .jit import kernel

# The friction sums blend boundary and film shear over FRICTION_BLEND_WIDTH h_c (Fischer-Burmeister),
# close to the paper's split at h_c (a blend over h_c..2 h_c moved rough Fbx far from it)
FRICTION_BLEND_WIDTH = 0.1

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
    one discrete map: chosen afresh each feedback, the rule's step count and the domain would move
    with the dynamics, resample the time history, jump the outputs by the discretisation error and
    make every warm start unusable."""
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
    # False for rough surfaces on a grid coarser than ROUGH_CONVERGED_DX_M (Fs and the asperity load
    # fraction may then be far from their grid-converged values; docs/ehl.md, "Resolution")
    grid_converged: bool = True

    def to_lubrication(self, s_grid) -> PairLubrication:
        """cm, Fs, Fr resampled (linearly) onto the dynamics' engagement positions s_grid."""
        s = np.asarray(s_grid, dtype=float)
        g = self.engagement_position
        inside = (s >= g[0] - 1e-12) & (s <= g[-1] + 1e-12)
        def rs(a):
            return np.where(inside, np.interp(s, g, a), 0.0)
        return PairLubrication(s, np.maximum(rs(self.mesh_damping_ns_per_m), 0.0), rs(self.sliding_friction_n),
                               rs(self.rolling_friction_n))


def film_weight(F: Fields) -> np.ndarray:
    """Share of film (viscous) shear at each node: 0 at contact nodes, 1 elsewhere (active set), or
    a smoothstep from 0 at h_c to 1 at (1 + FRICTION_BLEND_WIDTH) h_c (Fischer-Burmeister)."""
    if F.open is None:
        return (~F.contact).astype(float)
    return _blend(F.h, CONTACT_FILM_M, FRICTION_BLEND_WIDTH * CONTACT_FILM_M)


@kernel()
def _blend(h, h_c, width):
    """fields.smoothstep's value alone, in one pass (its numpy form was ~10 array passes a step)."""
    out = np.empty(h.shape[0])
    for i in range(h.shape[0]):
        t = (h[i] - h_c) / width
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        out[i] = t * t * (3.0 - 2.0 * t)
    return out


def friction_forces(p, F: Fields, st: Step, u1k: float, u2k: float, grid: Grid, lb: Lub, face: float, form: str,
                    weight: np.ndarray | None = None):
    """(cm, Fs, Fr, F1, F2, friction power from the grid) for one solved step (weight: film_weight(F)
    if the caller has it).

    Each node's shear is the film's (weight w) plus boundary friction mu_b p (weight 1 - w). Active
    set: w = 0 at contact nodes (h <= h_c), 1 elsewhere. Fischer-Burmeister: w = smoothstep from 0 at
    h_c to 1 at (1 + FRICTION_BLEND_WIDTH) h_c (film_weight), so that the forces are continuous where a node closes
    to a contact (the switch from viscous to boundary shear at one node changed Fs by 50 % for a
    1e-8 load change, measured on a rough window). The film shear is eta* du / h ("paper", Eq. 7-8)
    or tau0 asinh(eta du / (tau0 h)) ("eyring"), h held at h_c or above; the rolling shear h/2 dp/dx."""
    return step_outputs(p, F, st, u1k, u2k, grid, lb, face, form, weight)[:6]


def step_outputs(p, F: Fields, st: Step, u1k: float, u2k: float, grid: Grid, lb: Lub, face: float, form: str,
                 weight: np.ndarray | None = None):
    """friction_forces' six figures and the rest of a solved step's summary in one pass: (cm, Fs, Fr,
    F1, F2, friction power, asperity load fraction, h_min over the nodes with p > 0 (nan if none),
    p_max). The asperity load fraction is the load share of the closed part 1 - w of each node
    (active set: the contact nodes; Fischer-Burmeister: 1 - film_weight)."""
    w = film_weight(F) if weight is None else weight
    return _step_sums(np.ascontiguousarray(p, dtype=float), F.h, F.contact, F.etas, F.eta, w,
                      grid.dx * face, 1.0 / grid.dx, st.u1, st.u2, u1k, u2k, lb.mu_b, lb.tau0, form == "eyring")


@kernel()
def _step_sums(p, h_film, contact, etas, eta, w, area, inv_dx, u1, u2, u1k, u2k, mu_b, tau0, eyring):
    """step_outputs' sums in one pass (in numpy the friction sums were ~25 calls and 0.3 ms a step, the
    summary about ten more; the reference numpy form is tests/ehl_reference.friction_forces_reference). dp/dx as np.gradient: central inside,
    one-sided at the ends."""
    n = p.shape[0]
    hc = CONTACT_FILM_M
    du_k, du = u2k - u1k, u2 - u1
    sk, sg = np.sign(du_k), np.sign(du)
    cm = fs = roll_sum = tc = tb_sum = power = 0.0
    load = closed = 0.0
    h_min, p_max = np.inf, -np.inf
    for i in range(n):
        pi = p[i]
        load += pi
        closed += (1.0 - w[i]) * pi
        if pi > 0.0 and h_film[i] < h_min:
            h_min = h_film[i]
        if pi > p_max:
            p_max = pi
        hi = hc if contact[i] else h_film[i]
        if hi < hc:
            hi = hc
        wi = w[i]
        wbi = 1.0 - wi
        if i == 0:
            g = (p[1] - p[0]) * inv_dx
        elif i == n - 1:
            g = (p[n - 1] - p[n - 2]) * inv_dx
        else:
            g = (p[i + 1] - p[i - 1]) * (0.5 * inv_dx)
        if eyring:
            ck = tau0 * np.arcsinh(eta[i] * du_k / (tau0 * hi))
            cv = tau0 * np.arcsinh(eta[i] * du / (tau0 * hi))
        else:
            ck = etas[i] * du_k / hi
            cv = etas[i] * du / hi
        tb = mu_b * p[i] * sg
        roll = 0.5 * hi * g
        cm += wi * etas[i] / hi
        fs += wbi * mu_b * p[i] * sk + wi * ck
        roll_sum += wi * roll
        tc += wi * cv
        tb_sum += wbi * tb
        # power dissipated, node by node: tau at the surfaces times their velocities
        power += wi * (cv + roll) * u2 - wi * (cv - roll) * u1 + wbi * tb * du
    return (area * cm, area * fs, area * roll_sum, area * (tc - roll_sum + tb_sum), area * (tc + roll_sum + tb_sum),
            area * power, closed / load if load > 0.0 else 0.0, h_min if h_min < np.inf else np.nan, p_max)
