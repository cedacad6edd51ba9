"""Long sweeps as users run them: the progress bar's ETA, the per-point cache a killed sweep resumes
from, and a Dask cluster that loses a worker mid-sweep (reduced grid, smooth points)."""
import io
import os
import signal
import threading

import numpy as np
import pytest

from tribodyn.core.config import load_config
from tribodyn.core.study import DASK_RETRIES, CachedPoint, PointCache, coupled_sweep, default_executor
from tribodyn.core.sweep import progress_bar

SMALL = {"ehl.grid_points": 128, "ehl.max_dx_m": 8e-6, "dynamics.positions_per_cycle": 64}
KEYS = ("dte_rms_m", "fby_rms_n", "fbx_rms_n", "cm_max_ns_per_m", "residual", "iterations", "converged")


def _cfg():
    return load_config(None, dict(SMALL, **{"operating.mesh_frequency_hz": 3000.0}))


def _table(sweep):
    return np.array([[float(r[k]) for k in KEYS] for r in sweep.rows])


class _Summary:
    def __init__(self, cached=False):
        self.cached = cached

    def summary(self):
        return {"converged": True}


def test_progress_bar_shows_points_done_elapsed_and_an_eta_from_the_solved_points_only():
    t = [0.0]
    out = io.StringIO()
    bar = progress_bar(out, clock=lambda: t[0])
    bar(1, 5, 1000.0, _Summary(cached=True))      # read back from the cache: done, but took no time
    t[0] = 10.0
    bar(2, 5, 1100.0, _Summary())                 # one solved point in 10 s: 3 left -> 30 s
    t[0] = 30.0
    bar(3, 5, 1200.0, _Summary())                 # two solved in 30 s: 2 left -> 30 s
    lines = out.getvalue().splitlines()           # not a terminal: one line a point
    assert "1/5" in lines[0] and "1 cached" in lines[0] and "ETA -" in lines[0]
    assert "2/5" in lines[1] and "elapsed 10 s" in lines[1] and "ETA 30 s" in lines[1]
    assert "3/5" in lines[2] and "elapsed 30 s" in lines[2] and "ETA 30 s" in lines[2]
    t[0] = 90.0
    bar(5, 5, 1400.0, _Summary())
    assert out.getvalue().splitlines()[-1].endswith("elapsed 1 min 30 s, done")


class _Counting:
    """An executor that counts what it is given (and refuses everything when `refuse`)."""

    def __init__(self, inner, refuse=False):
        self.inner, self.refuse, self.submitted = inner, refuse, 0

    def submit(self, *a, **k):
        if self.refuse:
            raise AssertionError("a cached point was solved again")
        self.submitted += 1
        return self.inner.submit(*a, **k)


def test_a_killed_sweep_resumes_from_its_cached_points(tmp_path):
    cfg, freqs = _cfg(), [2900.0, 3000.0, 3100.0]
    cache = PointCache(tmp_path / "cache")
    with default_executor(2) as pool:
        first = coupled_sweep(cfg, freqs, executor=pool, cache=cache)
        assert len(list((tmp_path / "cache").glob("*.json"))) == 3
        again = coupled_sweep(cfg, freqs, executor=_Counting(pool, refuse=True), cache=cache)
        assert all(isinstance(r, CachedPoint) for r in again.results)
        np.testing.assert_array_equal(_table(again), _table(first))
        # a run killed after two points: the third is solved, the first two are read back
        victim = PointCache.key(cfg.replace_path("operating.mesh_frequency_hz", 3100.0),
                                ("coupled_sweep", freqs))
        (tmp_path / "cache" / f"{victim}.json").unlink()
        counting = _Counting(pool)
        resumed = coupled_sweep(cfg, freqs, executor=counting, cache=cache)
        assert counting.submitted == 1 and not isinstance(resumed.results[2], CachedPoint)
        np.testing.assert_array_equal(_table(resumed), _table(first))
        # another sweep (other frequencies: other continuation seeds) never reads these points
        other = _Counting(pool)
        coupled_sweep(cfg, [3000.0, 3100.0], executor=other, cache=cache)
        assert other.submitted == 2


def test_sweep_on_a_dask_cluster_that_loses_a_worker_mid_sweep_gives_the_same_numbers():
    import distributed
    cfg, freqs = _cfg(), [2700.0, 2800.0, 2900.0, 3000.0]
    with default_executor(2) as pool:
        ref = coupled_sweep(cfg, freqs, executor=pool)
    killed, stop = {}, threading.Event()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)              # worker address -> its process (started here)

        def kill_a_busy_worker():
            # as soon as the scheduler has a point on a worker, that worker's process dies (SIGKILL: no
            # clean shutdown); Dask reschedules its points on the others and the nanny restarts it
            while not stop.is_set() and not killed:
                busy = {a: list(k) for a, k in client.processing().items() if k}
                if busy:
                    addr = next(iter(busy))
                    killed[addr] = busy[addr]
                    os.kill(pids[addr], signal.SIGKILL)
                else:
                    stop.wait(0.02)

        killer = threading.Thread(target=kill_a_busy_worker)
        killer.start()
        try:
            res = coupled_sweep(cfg, freqs, executor=client.get_executor(retries=DASK_RETRIES))
        finally:
            stop.set()
            killer.join()
    assert killed and all(killed.values()), "no worker was killed while it held a point"
    assert [r["converged"] for r in res.rows] == [True] * len(freqs)
    a, b = _table(res), _table(ref)
    np.testing.assert_array_equal(a[:, KEYS.index("iterations")], b[:, KEYS.index("iterations")])
    # the same numbers: Dask workers and the default pool both run one BLAS thread a process
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)


_PARENT = """
import os, sys, time
from tribodyn.core.study import default_executor
ex = default_executor(1)
print(ex.submit(os.getpid).result(), flush=True)
ex.submit(time.sleep, 120)           # the worker is busy with a long point when the parent dies
time.sleep(120)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_a_killed_sweep_leaves_no_pool_worker_running(sig):
    import subprocess
    import sys
    import time
    from tribodyn.core.study import PARENT_POLL_S
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        time.sleep(0.5)                  # the long task has reached the worker
        os.kill(parent.pid, sig)
        parent.wait(10)
        deadline = time.monotonic() + 10 * PARENT_POLL_S + 5
        while time.monotonic() < deadline:
            try:
                os.kill(worker, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            os.kill(worker, signal.SIGKILL)
            pytest.fail(f"pool worker {worker} still running {10 * PARENT_POLL_S + 5:.0f} s after its parent died")
    finally:
        if parent.poll() is None:
            parent.kill()
