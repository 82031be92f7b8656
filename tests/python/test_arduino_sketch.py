"""The reference Arduino sketch, compiled for the host against a simulated MPU-6050.

Minimal stand-ins for the Arduino core (``Serial``, ``Wire``, ``micros``)
are written here; ``Wire`` is backed by a register file that records the
configuration writes and serves known sample counts.  The sketch's output is
decoded by the line-protocol driver: the registers it programs, the ranges
it announces and every sample must agree.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sparsemocap.sensors import arduino
from sparsemocap.sensors.base import G_STANDARD

SKETCH = Path(__file__).parents[2] / "examples" / "arduino" / "mpu6050_smc" / "mpu6050_smc.ino"

ARDUINO_H = r"""
#pragma once
#include <cstdint>
#include <cstdio>
#include <cstring>
#define HEX 16
uint32_t micros();
void delay(unsigned long ms);
struct SerialPort {
  void begin(long) {}
  void print(const char *s) { std::fputs(s, stdout); }
  void print(char c) { std::fputc(c, stdout); }
  void print(unsigned char v, int base) { std::printf(base == HEX ? "%X" : "%u", v); }
  void print(int v, int base) { std::printf(base == HEX ? "%X" : "%d", v); }
};
extern SerialPort Serial;
"""

WIRE_H = r"""
#pragma once
#include <cstdint>
struct TwoWire {
  void begin() {}
  void setClock(long) {}
  void beginTransmission(uint8_t addr);
  void write(uint8_t b);
  uint8_t endTransmission(bool stop = true);
  uint8_t requestFrom(uint8_t addr, uint8_t n);
  int available();
  int read();
};
extern TwoWire Wire;
"""

HOST_CPP = r"""
#include "Arduino.h"
#include "Wire.h"
#include <cstdlib>
SerialPort Serial;
TwoWire Wire;
static uint8_t regs[128];
static int pointer = -1, cursor = 0, remaining = 0, sample = 0;
static bool addressed_ok = false;
static uint32_t now_us = 0;
uint32_t micros() { return now_us; }
void delay(unsigned long ms) { now_us += ms * 1000; }
void TwoWire::beginTransmission(uint8_t addr) { addressed_ok = addr == 0x68; pointer = -1; }
void TwoWire::write(uint8_t b) {
  if (pointer < 0) { pointer = b; cursor = b; return; }
  regs[pointer] = b;
  std::fprintf(stderr, "W %02X %02X\n", pointer, b);
  ++pointer;
}
uint8_t TwoWire::endTransmission(bool) { return addressed_ok ? 0 : 2; }
static void fill_sample() {  // counts of sample k: ax = 100k, ay = -7k, az = 2048, gx..gz = k, -k, 3
  int16_t v[7] = {(int16_t)(100 * sample), (int16_t)(-7 * sample), 2048, 1234,
                  (int16_t)sample, (int16_t)-sample, 3};
  for (int i = 0; i < 7; ++i) { regs[0x3B + 2 * i] = (uint8_t)(v[i] >> 8); regs[0x3C + 2 * i] = (uint8_t)v[i]; }
}
uint8_t TwoWire::requestFrom(uint8_t addr, uint8_t n) {
  if (addr != 0x68) return 0;
  if (cursor == 0x3B) { fill_sample(); ++sample; }
  remaining = n;
  return n;
}
int TwoWire::available() { return remaining; }
int TwoWire::read() { --remaining; return regs[cursor++]; }
void setup();
void loop();
int main(int argc, char **argv) {
  regs[0x75] = 0x68;  // WHO_AM_I
  long iterations = argc > 1 ? std::atol(argv[1]) : 1000;
  setup();
  for (long i = 0; i < iterations; ++i) { loop(); now_us += 250; }
  return 0;
}
"""


@pytest.fixture(scope="module")
def sketch_binary(tmp_path_factory: pytest.TempPathFactory) -> Path:
    cxx = shutil.which("g++") or shutil.which("c++") or shutil.which("clang++")
    if cxx is None:
        pytest.skip("no C++ compiler")
    d = tmp_path_factory.mktemp("sketch")
    (d / "Arduino.h").write_text(ARDUINO_H)
    (d / "Wire.h").write_text(WIRE_H)
    (d / "host.cpp").write_text(HOST_CPP)
    (d / "sketch.cpp").write_text(SKETCH.read_text())
    exe = d / "sketch"
    cmd = [cxx, "-std=c++17", "-Wall", "-Wextra", "-Werror", "-I", str(d), "-include", "Arduino.h"]
    cmd += [str(d / "sketch.cpp"), str(d / "host.cpp"), "-o", str(exe)]
    result = subprocess.run(cmd, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return exe


def test_sketch_programs_the_mpu6050(sketch_binary: Path) -> None:
    result = subprocess.run([str(sketch_binary), "100"], capture_output=True, text=True, timeout=30)
    writes = [tuple(int(x, 16) for x in line.split()[1:]) for line in result.stderr.splitlines()]
    # PWR_MGMT_1 wake/PLL, CONFIG DLPF 3, SMPLRT_DIV 9 (100 Hz), GYRO/ACCEL_CONFIG FS_SEL 3 (±2000 °/s, ±16 g)
    assert writes == [(0x6B, 0x01), (0x1A, 0x03), (0x19, 9), (0x1B, 0x18), (0x1C, 0x18)]


def test_sketch_output_decodes_exactly(sketch_binary: Path) -> None:
    # 4000 iterations of 250 µs = 1 s: 100 samples at 100 Hz
    result = subprocess.run([str(sketch_binary), "4000"], capture_output=True, timeout=30)
    dec = arduino.LineDecoder("board")
    samples = dec.feed(result.stdout, 0.0)
    assert dec.stats.checksum_errors == 0 and dec.stats.bytes_discarded == 0 and dec.stats.dropped == 0
    assert dec.chip == "mpu6050" and (dec.accel_fs_g, dec.gyro_fs_dps) == (16, 2000)
    assert len(samples) in (100, 101)
    for k, s in enumerate(samples):
        counts = np.array([100 * k, -7 * k, 2048])
        np.testing.assert_allclose(s.accel, counts * 16 * G_STANDARD / 32768)
        np.testing.assert_allclose(s.gyro, np.radians(np.array([k, -k, 3]) * 2000 / 32768))
    steps = np.diff([s.device_time for s in samples])
    np.testing.assert_allclose(steps, 0.01, atol=3e-4)  # 100 Hz (the host loop ticks 250 µs)
    headers = result.stdout.count(b"$SMH,")
    assert headers == 1 + len(samples) // 100
