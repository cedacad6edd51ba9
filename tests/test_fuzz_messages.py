"""Property-based: the validation every subscription applies to what it receives never raises,
and whatever it accepts is usable by the code behind it (so a message that passes the check can
neither crash a node nor put NaN/inf into a result, a stream or the dashboard).

No DDS here: the nodes' own check functions on rclpy message objects (rclpy imported, never
initialised). The multi-process counterparts are tests/test_faults_input.py."""
from __future__ import annotations

import tempfile
import warnings
from types import SimpleNamespace

import numpy as np
from hypothesis import HealthCheck, given, settings, strategies as st
from rerun.error_utils import RerunWarning

from tribodyn.core.errors import InputError
from tribodyn.core.exchange import PairLubrication
from tribodyn.ros_nodes._common import check_solution, farray, nparray
from tribodyn.ros_nodes.dynamics_node import DynamicsNode
from tribodyn.ros_nodes.ehl_node import KIN_ARRAYS, kinematics_from_request
from tribodyn.ros_nodes.rerun_bridge import CHECKS
from tribodyn.ros_nodes.sensor_publisher import PeriodicSignals
from tribodyn_msgs.msg import EhlSnapshot, EngagementReply, EngagementRequest, SensorBlock, SolutionSummary

SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
N = 8


@st.composite
def arrays(draw, good: np.ndarray):
    """`good`, or a damaged copy of it: one entry replaced, truncated/extended, or arbitrary."""
    kind = draw(st.sampled_from(["good", "good", "entry", "length", "random"]))
    a = np.array(good, float)
    if kind == "entry" and a.size:
        a[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, -1.0, 0.0, 1e308]))
    elif kind == "length":
        a = a[:draw(st.integers(0, max(0, a.size - 1)))] if draw(st.booleans()) else np.append(a, 1.0)
    elif kind == "random":
        a = np.array(draw(st.lists(floats, max_size=N + 1)), float)
    return farray(a)


def _solution(draw) -> SolutionSummary:
    tau = np.arange(N) / N
    m = SolutionSummary(run_id="fuzz", converged=True,
                        mesh_frequency_hz=draw(st.one_of(st.just(3000.0), floats)),
                        cycle_position=draw(arrays(tau)))
    for j, name in enumerate(("fbx1_n", "fby1_n", "fbx2_n", "fby2_n", "dte_m", "mesh_force_n")):
        setattr(m, name, draw(arrays((j + 1) * np.sin(2 * np.pi * tau))))
    return m


@SETTINGS
@given(st.data())
def test_solution_check_never_raises_and_what_it_accepts_streams_finite_samples(data):
    m = _solution(data.draw)
    why = check_solution(m)
    assert isinstance(why, str)
    if not why:
        t = np.array(data.draw(st.lists(st.floats(0, 1e4), min_size=1, max_size=5)))
        x = PeriodicSignals(m).at(t)
        assert x.shape == (t.size, 5) and np.all(np.isfinite(x))


@SETTINGS
@given(st.data())
def test_request_validation_raises_only_what_the_ehl_node_catches(data):
    s = np.linspace(0.0, 1.0, N)
    good = {"load_n": 1e3 + s, "r1_m": 0.02 + s * 1e-3, "r2_m": 0.05 - s * 1e-3, "u1_m_s": 3 + s, "u2_m_s": 4 - s,
            "u1_kinematic_m_s": 3 + s, "u2_kinematic_m_s": 4 - s}
    m = EngagementRequest(run_id="fuzz", iteration=1, mesh_frequency_hz=data.draw(st.one_of(st.just(3000.0), floats)),
                          face_width_m=data.draw(st.one_of(st.just(0.02), floats)),
                          engagement_position=data.draw(arrays(s)))
    for k in KIN_ARRAYS:
        setattr(m, k, data.draw(arrays(good[k])))
    try:
        kin = kinematics_from_request(m)
    except (InputError, ValueError, TypeError):          # the EHL node's except clause
        return
    for k in ("engagement_position", *KIN_ARRAYS):
        a = np.asarray(getattr(kin, k))
        assert a.shape == kin.engagement_position.shape and np.all(np.isfinite(a)), k
    assert np.all(kin.load_n >= 0) and np.all(np.diff(kin.engagement_position) > 0)
    assert kin.mesh_frequency_hz > 0 and kin.face_width_m > 0


@SETTINGS
@given(st.data())
def test_reply_check_never_raises_and_what_it_accepts_the_loop_can_use(data):
    s = np.linspace(0.0, 1.0, N)
    se = np.linspace(0.0, 1.0, N + 3)
    fake = SimpleNamespace(pending=("run", 1, s.copy()), accepted=set(), cfg_digest="d" * 64)
    m = EngagementReply(run_id=data.draw(st.sampled_from(["run", "other"])), iteration=data.draw(st.sampled_from([1, 2])),
                        config_digest=data.draw(st.sampled_from(["d" * 64, "e" * 64])), status=EngagementReply.STATUS_OK,
                        engagement_position=data.draw(arrays(s)), mesh_damping_ns_per_m=data.draw(arrays(50 + s)),
                        sliding_friction_n=data.draw(arrays(5 + s)), rolling_friction_n=data.draw(arrays(1 + s)),
                        ehl_engagement_position=data.draw(arrays(se)), f1_n=data.draw(arrays(2 + se)),
                        f2_n=data.draw(arrays(3 + se)))
    why = DynamicsNode._check(fake, m)
    assert isinstance(why, str)
    if not why:
        lub = PairLubrication(nparray(m.engagement_position), nparray(m.mesh_damping_ns_per_m),
                              nparray(m.sliding_friction_n), nparray(m.rolling_friction_n))    # must not raise
        assert np.all(np.isfinite(lub.sliding_friction_n)) and np.all(lub.mesh_damping_ns_per_m >= 0)
        assert np.all(np.isfinite(nparray(m.f1_n))) and nparray(m.f1_n).shape == nparray(m.ehl_engagement_position).shape


_DASH = {}


def _dashboard():
    if "d" not in _DASH:
        from tribodyn.ros_nodes.dashboard import Dashboard
        _DASH["d"] = Dashboard(tempfile.mkdtemp(prefix="tribodyn-fuzz-") + "/fuzz.rrd")
    return _DASH["d"]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_dashboard_checks_never_raise_and_what_they_accept_is_logged(data):
    x = np.linspace(-1e-4, 1e-4, N)
    snap = EhlSnapshot(run_id="fuzz", x_m=data.draw(arrays(x)), pressure_pa=data.draw(arrays(1e9 * (1 - (x / 1e-4) ** 2))),
                       film_m=data.draw(arrays(1e-7 + 0 * x)))
    blk = SensorBlock(run_id="fuzz", sample_rate_hz=data.draw(st.one_of(st.just(51200.0), floats)),
                      channel_names=data.draw(st.sampled_from([["fbx1", "dte"], [], ["a", "b", "c"]])),
                      samples=data.draw(arrays(np.arange(6.0))))
    dash = _dashboard()
    for kind, msg, log in (("snapshot", snap, dash.snapshot), ("sensor block", blk, dash.sensor_block),
                           ("solution", _solution(data.draw), dash.solution)):
        why = CHECKS[kind](msg)
        assert isinstance(why, str)
        if not why:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RerunWarning)  # rerun drops a column it refuses, with a warning
                log(msg)                                      # accepted: rerun takes all of it
