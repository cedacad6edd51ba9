"""The tribodyn rerun dashboard (no rclpy): fed live by the rerun bridge node, or from an MCAP
recording by `tribodyn rerun FILE.mcap`. Messages may be rclpy messages or mcap_ros2 decoded
ones (attribute access either way).

Entities (timeline `sim_time`, a duration; sim time 0 = mesh-cycle position 0):
  sensors/{fbx1,fby1,fbx2,fby2} [N], sensors/dte [m]     the streamed virtual sensors
  cycle/{dte_m,fbx1_n,fby1_n,fbx2_n,fby2_n,mesh_force_n}  the converged cycle (t = tau / fm)
  pairs/pair{j}/{sliding_friction_n,rolling_friction_n,mesh_damping_ns_per_m,tooth_force_n}
                                                         Fs, Fr, cm, W_T of pair j over the cycle
  convergence/residual (timeline `iteration`), convergence/residual_log10 (static bar chart)
  ehl/pressure, ehl/film                                 p(x), h(x) snapshots along the path of
                                                         contact (x [um]; -p [MPa], -h [nm]: up is +)
  summary                                                the solution summary (text)
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

import rerun as rr
import rerun.blueprint as rrb

FORCE_CHANNELS = ("fbx1", "fby1", "fbx2", "fby2")
CYCLE = ("dte_m", "fbx1_n", "fby1_n", "fbx2_n", "fby2_n", "mesh_force_n")
PAIR_FIELDS = ("sliding_friction_n", "rolling_friction_n", "mesh_damping_ns_per_m", "tooth_force_n")
FILM_CLIP_NM = 3000.0


def _a(x) -> np.ndarray:
    return np.asarray(x, dtype=float)


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="sensors", contents=["sensors/dte"], name="DTE [m]"),
                rrb.TimeSeriesView(origin="sensors", contents=[f"sensors/{c}" for c in FORCE_CHANNELS],
                                   name="Bearing forces Fbx, Fby, pinion (1) and gear (2) [N]"),
            ),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="pairs", contents="pairs/**/sliding_friction_n",
                                   name="Fs per pair over the mesh cycle [N]"),
                rrb.TimeSeriesView(origin="pairs", contents="pairs/**/rolling_friction_n",
                                   name="Fr per pair over the mesh cycle [N]"),
                rrb.TimeSeriesView(origin="pairs", contents="pairs/**/mesh_damping_ns_per_m",
                                   name="cm per pair over the mesh cycle [N s/m]"),
            ),
            rrb.Horizontal(
                rrb.BarChartView(origin="convergence/residual_log10", name="Eq. 12 residual, log10, per iteration"),
                rrb.Spatial2DView(origin="ehl/pressure", name="EHL pressure: x [um] vs -p [MPa]"),
                rrb.Spatial2DView(origin="ehl/film", name="EHL film: x [um] vs -h [nm] (clipped)"),
                rrb.TextDocumentView(origin="summary", name="Solution summary"),
            ),
        ),
        rrb.TimePanel(timeline="sim_time"),
        collapse_panels=False,
    )


def _durations(t_s: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(t_s) * 1e9).astype("int64").astype("timedelta64[ns]")


class Dashboard:
    """A rerun recording written to `path` (headless); spawn=True also opens a live viewer."""

    def __init__(self, path: str | Path, spawn: bool = False, application_id: str = "tribodyn"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream(application_id)
        bp = blueprint()
        if spawn:
            self.rec.spawn(default_blueprint=bp)
        self.rec.save(str(self.path), default_blueprint=bp)
        self.snapshots = 0
        self.blocks = 0
        self.solutions = 0
        self.closed = False

    # -- messages -------------------------------------------------------------------------------
    def solution(self, m):
        self.solutions += 1
        fm = float(m.mesh_frequency_hz)
        tau = _a(m.cycle_position)
        times = _durations(tau / fm)
        for name in CYCLE:
            self.rec.send_columns(f"cycle/{name}", indexes=[rr.TimeColumn("sim_time", duration=times)],
                                  columns=rr.Scalars.columns(scalars=_a(getattr(m, name))))
        n_pairs = int(m.pairs)
        for name in PAIR_FIELDS:
            arr = _a(getattr(m, f"pair_{name}"))
            if n_pairs == 0 or arr.size != n_pairs * tau.size:
                continue
            arr = arr.reshape(n_pairs, tau.size)
            for j in range(n_pairs):
                self.rec.send_columns(f"pairs/pair{j}/{name}", indexes=[rr.TimeColumn("sim_time", duration=times)],
                                      columns=rr.Scalars.columns(scalars=arr[j]))
        res = _a(m.residual_history)
        if res.size:
            self.rec.send_columns("convergence/residual",
                                  indexes=[rr.TimeColumn("iteration", sequence=np.arange(1, res.size + 1))],
                                  columns=rr.Scalars.columns(scalars=res))
            self.rec.log("convergence/residual_log10", rr.BarChart(np.log10(np.maximum(res, 1e-300))), static=True)
        try:
            summ = json.dumps(json.loads(m.summary_json), indent=2)
        except (ValueError, TypeError):
            summ = str(m.summary_json)
        text = (f"run {m.run_id}: converged={bool(m.converged)} after {int(m.iterations)} iterations\n"
                f"DTE rms {float(m.dte_rms_m):.4g} m, Fby rms {float(m.fby_rms_n):.4g} N, "
                f"Fbx rms {float(m.fbx_rms_n):.4g} N (paper's rms, Q = {int(m.harmonics)})\n\n{summ}")
        self.rec.log("summary", rr.TextDocument(text), static=True)

    def snapshot(self, m):
        x_um = _a(m.x_m) * 1e6
        p = _a(m.pressure_pa) / 1e6
        h = np.minimum(_a(m.film_m) * 1e9, FILM_CLIP_NM)
        label = f"iteration {int(m.iteration)}, s = {float(m.engagement_position):.3f}"
        # static: visible whatever timeline is selected; one entity per snapshot, labelled
        self.rec.log(f"ehl/pressure/s{self.snapshots:03d}", rr.LineStrips2D([np.column_stack([x_um, -p])], labels=[label]),
                     static=True)
        self.rec.log(f"ehl/film/s{self.snapshots:03d}", rr.LineStrips2D([np.column_stack([x_um, -h])], labels=[label]),
                     static=True)
        self.snapshots += 1

    def sensor_block(self, m):
        names = list(m.channel_names)
        n = len(names)
        x = _a(m.samples)
        if n == 0 or x.size % n:
            return
        x = x.reshape(-1, n)
        t0 = int(m.header.stamp.sec) * 10**9 + int(m.header.stamp.nanosec)
        idx = np.arange(x.shape[0])
        times = (t0 + np.round(idx * 1e9 / float(m.sample_rate_hz)).astype("int64")).astype("timedelta64[ns]")
        for c, name in enumerate(names):
            self.rec.send_columns(f"sensors/{name}", indexes=[rr.TimeColumn("sim_time", duration=times)],
                                  columns=rr.Scalars.columns(scalars=x[:, c]))
        self.blocks += 1

    def close(self):
        if self.closed:
            return
        self.closed = True
        self.rec.flush()
        self.rec.disconnect()


def from_mcap(mcap_path: str | Path, rrd_path: str | Path, spawn: bool = False) -> dict:
    """Convert a tribodyn MCAP recording into the dashboard; returns counts per kind."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    dash = Dashboard(rrd_path, spawn=spawn)
    counts = {"solution": 0, "snapshot": 0, "sensor_block": 0}
    with open(mcap_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            name = schema.name.split("/")[-1]
            if name == "SolutionSummary":
                dash.solution(decoded); counts["solution"] += 1
            elif name == "EhlSnapshot":
                dash.snapshot(decoded); counts["snapshot"] += 1
            elif name == "SensorBlock":
                dash.sensor_block(decoded); counts["sensor_block"] += 1
    dash.close()
    return counts
