"""Soak: a long sensor stream through the sensor publisher and the recorder, reliable profile.

    ../shared/tools/netns-run .venv/bin/python -m bench soak

The dynamics node (uncoupled: the stream, not the solve, is under test) publishes a solution;
the sensor publisher streams it with stream_reliability:=reliable at TRIBODYN_SOAK_RATE samples
per second per channel (5 channels, blocks of TRIBODYN_SOAK_BLOCK), paced at real_time_factor
TRIBODYN_SOAK_RTF, until TRIBODYN_SOAK_SAMPLES samples per channel went out; the recorder
(stream_reliability:=reliable) writes sensors, dte, both wrenches and /clock to an MCAP. After
the stream the recorder is stopped (SIGINT: file closed with its summary) and the file read
back: every block sequence number, every sample. RSS (VmRSS) of the publisher and the recorder
is sampled every 0.5 s. Prints samples, seconds, rate, lost, RSS start/middle/end, and one
`RESULT {json}` line (tests/test_faults_soak.py runs a shorter one). Defaults: 2e7 samples
(6.5 min of sim time at 51.2 kS/s, RTF 4: about 100 s of wall time).
"""
from __future__ import annotations

import ast
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from tribodyn.ros_env import apply_loopback_env

apply_loopback_env()

WRENCH_RATE = 50.0


def _rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def soak(samples: int, rate: float, rtf: float, block: int, work: Path, echo=print) -> dict:
    from tribodyn.ros_nodes.supervisor import NodeSpec, Supervisor
    duration = samples / rate
    out = work / "soak.mcap"
    logs = work / "logs"
    topics = "[/tribodyn/sensors,/tribodyn/dte,/tribodyn/bearing1/wrench,/tribodyn/bearing2/wrench,/clock]"
    specs = [NodeSpec("recorder", "tribodyn.ros_nodes.recorder",
                      ["-p", f"output:={out}", "-p", f"topics:={topics}", "-p", "stream_reliability:=reliable"],
                      restart=False),
             NodeSpec("sensor_publisher", "tribodyn.ros_nodes.sensor_publisher",
                      ["-p", f"sample_rate_hz:={rate}", "-p", f"block_size:={block}", "-p", f"duration_s:={duration}",
                       "-p", f"real_time_factor:={rtf}", "-p", "stream_reliability:=reliable",
                       "-p", "wait_for_subscribers:=1", "-p", f"wrench_rate_hz:={WRENCH_RATE}"], restart=False),
             NodeSpec("dynamics", "tribodyn.ros_nodes.dynamics_node",
                      ["-p", "coupled:=false", "-p",
                       "overrides:=[dynamics.positions_per_cycle=64,ehl.grid_points=128]"], restart=False)]
    sup = Supervisor(specs, log_dir=logs, echo=echo)

    def log(name):
        p = logs / f"{name}.log"
        return p.read_text(errors="replace") if p.is_file() else ""

    def wait(name, text, timeout):
        end = time.monotonic() + timeout
        while text not in log(name):
            if time.monotonic() > end or any(ch.exited is not None for ch in sup.children.values()):
                raise RuntimeError(f"no {text!r} from {name}:\n{log(name)[-3000:]}")
            sup.poll()
            time.sleep(0.05)

    rss = {"sensor_publisher": [], "recorder": []}

    def sample_rss():
        for name in rss:
            rss[name].append(_rss_kib(sup.pid(name)))

    sup.start()
    try:
        wait("sensor_publisher", "stream started", 180)
        t0 = time.monotonic()
        sample_rss()
        end = t0 + duration / (rtf if rtf > 0 else 1.0) + 300
        while "stream complete" not in log("sensor_publisher"):
            if time.monotonic() > end:
                raise RuntimeError("stream did not complete:\n" + log("sensor_publisher")[-3000:])
            sup.poll()
            time.sleep(0.5)
            sample_rss()
        wall = time.monotonic() - t0
        time.sleep(1.0)                              # the last reliable blocks reach the recorder
        sample_rss()
    finally:
        codes = sup.stop(grace_s=30)
    line = [ln for ln in log("sensor_publisher").splitlines() if "stream complete" in ln][-1]
    stats = ast.literal_eval(line.split("stream complete", 1)[1].strip())

    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from tribodyn_msgs.msg import SensorBlock
    seq, got_samples, per_topic = [], 0, {}
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for _, ch, m in reader.iter_messages(topics=["/tribodyn/sensors"], log_time_order=False):
            b = deserialize_message(m.data, SensorBlock)
            seq.append(int(b.sequence))
            got_samples += len(b.samples) // len(b.channel_names)
    for cid, n in summary.statistics.channel_message_counts.items():
        per_topic[summary.channels[cid].topic] = int(n)
    blocks = int(stats["blocks"])
    lost_blocks = len(set(range(blocks)) - set(seq))

    def mib(k):
        return round(k / 1024.0, 1)
    res = {"samples": int(stats["samples"]), "samples_recorded": got_samples, "channels": int(stats["channels"]),
           "blocks": blocks, "blocks_recorded": len(seq), "lost_blocks": lost_blocks,
           "lost_samples": int(stats["samples"]) - got_samples, "duplicates": len(seq) - len(set(seq)),
           "in_order": seq == sorted(seq), "seconds": round(wall, 2),
           "rate_samples_per_s": round(int(stats["samples"]) / wall, 1), "sample_rate_hz": rate,
           "real_time_factor": rtf, "recorded_messages": per_topic, "node_exit_codes": codes,
           "mcap_bytes": out.stat().st_size}
    for name, series in rss.items():
        series = [s for s in series if s > 0]
        res[f"rss_{name}_mib"] = {"start": mib(series[0]), "middle": mib(series[len(series) // 2]),
                                  "end": mib(series[-1]), "max": mib(max(series)),
                                  "growth": mib(series[-1] - series[0])}
    return res


def main():
    samples = int(float(os.environ.get("TRIBODYN_SOAK_SAMPLES", "2e7")))
    rate = float(os.environ.get("TRIBODYN_SOAK_RATE", "51200"))
    rtf = float(os.environ.get("TRIBODYN_SOAK_RTF", "4"))
    block = int(os.environ.get("TRIBODYN_SOAK_BLOCK", "1024"))
    keep = os.environ.get("TRIBODYN_SOAK_DIR")
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="tribodyn-soak-"))
    work.mkdir(parents=True, exist_ok=True)
    print(f"soak: {samples:.3g} samples per channel x 5 channels at {rate:g} S/s, real-time factor {rtf:g}, "
          f"blocks of {block}, reliable stream, recording to {work / 'soak.mcap'}", flush=True)
    r = soak(samples, rate, rtf, block, work, echo=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"samples {r['samples']} (recorded {r['samples_recorded']}), seconds {r['seconds']}, "
          f"rate {r['rate_samples_per_s'] / 1e3:.1f} kS/s per channel, lost {r['lost_samples']} samples "
          f"({r['lost_blocks']} of {r['blocks']} blocks), duplicates {r['duplicates']}", flush=True)
    for name in ("sensor_publisher", "recorder"):
        m = r[f"rss_{name}_mib"]
        print(f"RSS {name}: start {m['start']} MiB, middle {m['middle']} MiB, end {m['end']} MiB "
              f"(growth {m['growth']} MiB, max {m['max']} MiB)", flush=True)
    print("RESULT " + json.dumps(r), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
