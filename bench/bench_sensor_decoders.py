"""Throughput of the sensor packet decoders (bytes in, samples out), pure Python.

    python bench/bench_sensor_decoders.py [--samples 20000] [--chunk 512]

Each protocol's stream is built with the drivers' own encoders (what the
device sends), then fed in ``--chunk``-byte reads, as a serial port delivers
it.  A body-worn rig needs at most 6 sensors × 200 Hz = 1,200 samples/s.
"""

from __future__ import annotations

import argparse
import struct
import time

from sparsemocap.sensors import arduino, bno08x, witmotion, xsens


def _streams(n: int) -> dict[str, tuple[type, bytes]]:
    wit = b"".join(
        witmotion.encode_packet(0x59, (32767, 0, 0, 0))
        + witmotion.encode_packet(0x52, (i % 100, 0, 0, 0))
        + witmotion.encode_packet(0x51, (i % 1000, 0, 2048, 0))
        for i in range(n)
    )
    xb = b"".join(
        xsens.message(
            xsens.MID_MTDATA2,
            xsens.mtdata2_item(xsens.ID_PACKET_COUNTER, struct.pack(">H", i & 0xFFFF))
            + xsens.mtdata2_item(xsens.ID_SAMPLE_TIME_FINE, struct.pack(">I", 100 * i))
            + xsens.mtdata2_item(xsens.ID_QUATERNION, struct.pack(">4f", 1, 0, 0, 0))
            + xsens.mtdata2_item(xsens.ID_ACCELERATION, struct.pack(">3f", 0.1, 9.8, 0.2))
            + xsens.mtdata2_item(xsens.ID_RATE_OF_TURN, struct.pack(">3f", 0, 0, 0)),
        )
        for i in range(n)
    )
    rvc = b"".join(bno08x.encode_frame(i, (i % 3600, 0, 0), (0, 0, 1000)) for i in range(n))
    line = arduino.header_line("mpu6050", 16, 2000, 100) + b"".join(
        arduino.data_line(i, 10_000 * i, (i % 1000, -5, 2048), (1, 2, 3)) for i in range(n)
    )
    return {
        "witmotion": (witmotion.WitMotionDecoder, wit),
        "xsens": (xsens.XbusDecoder, xb),
        "bno08x": (bno08x.RvcDecoder, rvc),
        "arduino": (arduino.LineDecoder, line),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--chunk", type=int, default=512)
    args = ap.parse_args()
    print(
        f"{'protocol':10s} {'samples/s':>10s} {'MB/s':>6s}  ({args.samples} samples, {args.chunk}-byte reads)"
    )
    for name, (make, blob) in _streams(args.samples).items():
        dec = make()
        t0 = time.perf_counter()
        n = 0
        for k in range(0, len(blob), args.chunk):
            n += len(dec.feed(blob[k : k + args.chunk], 0.0))
        dt = time.perf_counter() - t0
        assert n == args.samples and dec.stats.checksum_errors == 0
        print(f"{name:10s} {n / dt:10,.0f} {len(blob) / dt / 1e6:6.2f}")


if __name__ == "__main__":
    main()
