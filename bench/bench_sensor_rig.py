"""Frame delivery of the sensor rig with simulated serial devices (pty pairs, no hardware).

    python bench/bench_sensor_rig.py [--seconds 8] [--fps 30] [--rate 100]

Four devices (WitMotion, BNO08x, Arduino line protocol, Xsens) stream at
``--rate`` Hz into pseudo-terminals; the rig reads them and yields frames at
``--fps``.  Prints how many frames had every sensor healthy, the drivers'
error counters, and how late each frame was delivered beyond the configured
latency (thread scheduling, interpolation, locking).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from sensor_sim import PtyDevice, StreamingDevice

from sparsemocap.sensors.config import parse_config
from sparsemocap.sensors.rig import SensorRig

DRIVERS = {"lwrist": "witmotion", "rwrist": "bno08x", "lankle": "arduino", "rankle": "xsens"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--latency", type=float, default=0.05)
    args = ap.parse_args()
    devs = {site: PtyDevice() for site in DRIVERS}
    table = {
        site: {
            "driver": DRIVERS[site],
            "port": dev.path,
            **({"configure": False} if DRIVERS[site] == "xsens" else {}),
        }
        for site, dev in devs.items()
    }
    rig = SensorRig(parse_config({"rig": {"timeout": 0.3, "latency": args.latency}, "sensor": table}))
    n = int((args.seconds + 2) * args.rate)
    players = [
        StreamingDevice(d, DRIVERS[s], np.tile([0.0, 9.81, 0.0], (n, 1)), args.rate) for s, d in devs.items()
    ]
    late, healthy = [], 0
    with rig:
        time.sleep(0.3)  # ports open before the devices talk
        for p in players:
            p.start()
        t0 = None
        for frame in rig.frames(args.fps, args.seconds):
            now = time.monotonic()
            t0 = now - frame.time - args.latency if t0 is None else t0
            late.append(now - (t0 + frame.time + args.latency))
            healthy += all(h == "ok" for h in frame.health.values())
    for p in players:
        p.stop()
    for d in devs.values():
        d.close()
    ms = np.array(late[1:]) * 1000
    print(f"{len(late)} frames at {args.fps:g} fps, {healthy} with all {len(devs)} sensors ok")
    print(
        f"delivery beyond the {args.latency * 1000:.0f} ms latency: mean {ms.mean():.2f} ms, max {ms.max():.2f} ms"
    )
    for site, st in rig.stats().items():
        print(f"  {site:7s} {DRIVERS[site]:9s} {st.as_dict()}")


if __name__ == "__main__":
    main()
