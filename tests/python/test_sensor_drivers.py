"""Sensor drivers, byte-exactly against simulated devices on pty pairs (no hardware)."""

from __future__ import annotations

import os
import random
import struct
import threading
import time

import numpy as np
import pytest

pytest.importorskip("serial")

from sensor_sim import (
    ARDUINO_HEADER,
    PtyDevice,
    arduino_sample,
    bno_sample,
    witmotion_sample,
    xsens_sample,
)

from sparsemocap.errors import SensorError
from sparsemocap.sensors import arduino, bno08x, witmotion, xsens
from sparsemocap.sensors.base import SerialTransport

N = 40

PROTOCOLS = {
    "witmotion": (lambda t: witmotion.WitMotionDriver(t, "dev"), witmotion_sample, b""),
    "xsens": (lambda t: xsens.XsensDriver(t, "dev", outputs=None), xsens_sample, b""),
    "bno08x": (lambda t: bno08x.Bno08xRvcDriver(t, "dev"), bno_sample, b""),
    "arduino": (lambda t: arduino.ArduinoDriver(t, "dev"), arduino_sample, ARDUINO_HEADER),
}


@pytest.fixture
def pty():
    dev = PtyDevice()
    yield dev
    dev.close()


def _make(name: str, dev: PtyDevice):
    factory, sample, preamble = PROTOCOLS[name]
    driver = factory(SerialTransport(dev.path, 115200))
    assert driver.read(0.0) == []  # opens the port (pyserial flushes its input on open)
    packets = [sample(i) for i in range(N)]
    return driver, packets, preamble


def _read_all(driver, want: int, timeout: float = 3.0) -> list:
    got: list = []
    deadline = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < deadline:
        got += driver.read(0.05)
    return got


def _check(samples, packets) -> None:
    assert len(samples) == len(packets)
    for s, (_, expected) in zip(samples, packets):
        assert s.device == "dev"
        np.testing.assert_allclose(s.accel, expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", PROTOCOLS)
def test_clean_stream(pty, name):
    driver, packets, preamble = _make(name, pty)
    pty.write(preamble + b"".join(p for p, _ in packets))
    samples = _read_all(driver, N)
    _check(samples, packets)
    st = driver.stats
    assert (st.checksum_errors, st.dropped, st.resyncs, st.bytes_discarded) == (0, 0, 0, 0)
    assert st.packets == {"witmotion": 3 * N, "arduino": N + 1}.get(name, N)
    times = [s.time for s in samples]
    assert all(b >= a for a, b in zip(times, times[1:]))
    driver.close()


@pytest.mark.parametrize("name", PROTOCOLS)
def test_torn_packets(pty, name):
    """Every packet split at every byte boundary across reads decodes the same."""
    driver, packets, preamble = _make(name, pty)
    stream = preamble + b"".join(p for p, _ in packets)
    rng = random.Random(1)
    samples = []
    pos = 0
    while pos < len(stream):
        n = rng.randint(1, 7)
        pty.write(stream[pos : pos + n])
        pos += n
        samples += driver.read(0.002)
    samples += _read_all(driver, N - len(samples))
    _check(samples, packets)
    assert driver.stats.checksum_errors == 0 and driver.stats.bytes_discarded == 0


@pytest.mark.parametrize("name", PROTOCOLS)
def test_bad_checksum_is_counted_and_dropped(pty, name):
    driver, packets, preamble = _make(name, pty)
    bad = 7
    raw = [bytearray(p) for p, _ in packets]
    # flip one bit of a payload byte (for witmotion: the acceleration packet, its first 11 bytes)
    raw[bad][5] ^= 0x04
    pty.write(preamble + b"".join(raw))
    samples = _read_all(driver, N - 1)
    _check(samples, packets[:bad] + packets[bad + 1 :])
    assert driver.stats.checksum_errors == 1


@pytest.mark.parametrize("name", PROTOCOLS)
def test_garbage_between_packets(pty, name):
    driver, packets, preamble = _make(name, pty)
    junk = [b"\x00\x01\x02", b"hello\n" if name != "arduino" else b"hello", b"\x13" * 30]
    stream = bytearray(preamble)
    for i, (p, _) in enumerate(packets):
        stream += p
        if i % 5 == 2:
            stream += junk[i % 3]
    pty.write(bytes(stream))
    samples = _read_all(driver, N)
    _check(samples, packets)
    assert driver.stats.resyncs >= 1 and driver.stats.bytes_discarded > 0
    assert driver.stats.checksum_errors == 0


@pytest.mark.parametrize("name", PROTOCOLS)
def test_random_garbage_keeps_every_good_packet(pty, name):
    """Random bytes (including header bytes) never hide a good packet."""
    driver, packets, preamble = _make(name, pty)
    rng = random.Random(7)
    stream = bytearray(preamble)
    for p, _ in packets:
        stream += bytes(rng.randrange(256) for _ in range(rng.randint(0, 12)))
        if name == "arduino":
            stream += b"\n"  # a line protocol needs the line start back
        stream += p
    pty.write(bytes(stream))
    samples = _read_all(driver, N, timeout=2.0)
    want = [tuple(np.round(e, 9)) for _, e in packets]
    got = [tuple(np.round(s.accel, 9)) for s in samples]
    it = iter(got)
    assert all(any(g == w for g in it) for w in want), "a good packet was lost"


@pytest.mark.parametrize("name", PROTOCOLS)
def test_silent_device_returns_within_timeout(pty, name):
    driver, _, _ = _make(name, pty)
    t0 = time.monotonic()
    assert driver.read(0.2) == []
    assert time.monotonic() - t0 < 1.2  # returned, did not hang


@pytest.mark.parametrize("name", PROTOCOLS)
def test_unplugged_mid_stream(pty, name):
    driver, packets, preamble = _make(name, pty)
    half = N // 2
    pty.write(preamble + b"".join(p for p, _ in packets[:half]))
    kept = _read_all(driver, half)
    pty.write(packets[half][0][:5])  # a torn packet, then the cable goes
    time.sleep(0.05)
    pty.unplug()
    with pytest.raises(SensorError, match=pty.path):
        for _ in range(50):
            kept += driver.read(0.05)
    _check(kept, packets[:half])


def test_missing_port_names_it():
    driver = witmotion.WitMotionDriver(SerialTransport("/dev/does-not-exist-sparsemocap", 115200))
    with pytest.raises(SensorError, match="does-not-exist-sparsemocap"):
        driver.read(0.01)


def test_missing_pyserial_says_what_to_install(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_serial(name, *a, **k):
        if name == "serial" or name.startswith("serial."):
            raise ImportError("No module named 'serial'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_serial)
    with pytest.raises(SensorError, match=r"sparsemocap\[serial\]"):
        SerialTransport("/dev/null").read(0.0)


# ------------------------------------------------------------------ protocol details


def test_witmotion_orientation_gyro_and_angles():
    dec = witmotion.WitMotionDecoder("w")
    # yaw 90° (about the vertical Z of the device's world) from the angle packet
    stream = witmotion.encode_packet(0x53, (0, 0, 16384, 0))
    stream += witmotion.encode_packet(0x52, (16384, 0, 0, 0))
    stream += witmotion.encode_packet(0x51, (0, 0, 2048, 0))
    (s,) = dec.feed(stream, 1.0)
    np.testing.assert_allclose(s.accel, [0, 0, 9.80665], atol=1e-12)
    np.testing.assert_allclose(s.gyro, [np.radians(1000), 0, 0], rtol=1e-12)
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(s.orientation)
    # sensor z (up in the device world) maps to world +Y; sensor x, yawed 90° about up
    np.testing.assert_allclose(rot.apply([0, 0, 1]), [0, 1, 0], atol=1e-9)
    np.testing.assert_allclose(rot.apply([1, 0, 0]), [0, 0, -1], atol=1e-9)


def test_witmotion_commands_are_byte_exact(pty):
    driver = witmotion.WitMotionDriver(SerialTransport(pty.path, 115200), rate_hz=100)
    driver.start()
    sent = pty.read_available()
    assert sent == bytes.fromhex("FFAA6988B5FFAA030900FFAA000000")
    driver.set_baud(9600)
    assert pty.read_available() == bytes.fromhex("FFAA6988B5FFAA040200FFAA000000")
    with pytest.raises(SensorError, match="7 Hz"):
        witmotion.WitMotionDriver(SerialTransport(pty.path), rate_hz=7)


def test_xbus_messages_and_checksum():
    assert xsens.message(0x30) == bytes.fromhex("FAFF3000D1")
    assert xsens.message(0x10) == bytes.fromhex("FAFF1000F1")
    long = xsens.message(0x36, bytes(300))
    assert long[3] == 0xFF and (long[4] << 8 | long[5]) == 300 and sum(long[1:]) % 256 == 0
    dec = xsens.XbusDecoder("x")
    items = xsens.mtdata2_item(xsens.ID_ACCELERATION, struct.pack(">3f", 1, 2, 3)) + bytes(280)
    (s,) = dec.feed(xsens.message(0x36, items), 0.0)
    np.testing.assert_allclose(s.accel, [1, 2, 3])


def test_xsens_counter_gaps_time_and_quaternion():
    dec = xsens.XbusDecoder("x")
    out = []
    for i in (0, 1, 2, 5, 6):  # 3 and 4 lost
        out += dec.feed(xsens_sample(i)[0], 100.0 + i * 0.01)
    assert dec.stats.dropped == 2
    assert [s.device_time for s in out] == pytest.approx([0.1 + 0.01 * i for i in (0, 1, 2, 5, 6)])
    np.testing.assert_allclose(out[0].gyro, [0.1, 0.2, 0.3], rtol=1e-6)
    from scipy.spatial.transform import Rotation

    # identity in ENU: sensor z is world up (+Y)
    np.testing.assert_allclose(Rotation.from_quat(out[0].orientation).apply([0, 0, 1]), [0, 1, 0], atol=1e-7)
    # float64 format, NED coordinates (id low nibble 0x7): identity in NED -> sensor z points down
    items = xsens.mtdata2_item(0x4023, struct.pack(">3d", 0, 0, -9.8))
    items += xsens.mtdata2_item(0x2017, struct.pack(">4d", 1, 0, 0, 0))
    (s,) = dec.feed(xsens.message(0x36, items), 1.0)
    np.testing.assert_allclose(s.accel, [0, 0, -9.8])
    np.testing.assert_allclose(Rotation.from_quat(s.orientation).apply([0, 0, 1]), [0, -1, 0], atol=1e-12)
    # fp12.20 (id low bits 01): 9.5 m/s^2 = 9.5 * 2^20
    items = xsens.mtdata2_item(0x4021, struct.pack(">3i", int(9.5 * 2**20), -(2**19), 1))
    (s,) = dec.feed(xsens.message(0x36, items), 2.0)
    np.testing.assert_allclose(s.accel, [9.5, -0.5, 2**-20])


def test_xsens_start_handshake(pty):
    """GoToConfig, SetOutputConfiguration, GoToMeasurement against a device that acks."""
    received: list[bytes] = []

    def device() -> None:
        dec = xsens.XbusDecoder("sim")
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and len(received) < 3:
            data = pty.read_available(0.1)
            if not data:
                continue
            dec.feed(data, 0.0)
            for mid, payload in dec.replies:
                received.append(xsens.message(mid, payload))
                pty.write(xsens.message(mid + 1))
            dec.replies.clear()

    th = threading.Thread(target=device, daemon=True)
    th.start()
    driver = xsens.XsensDriver(SerialTransport(pty.path), outputs=((0x4020, 100), (0x1020, 0xFFFF)))
    driver.start()
    th.join(3)
    assert received == [
        xsens.message(0x30),
        xsens.message(0xC0, bytes.fromhex("402000641020FFFF")),
        xsens.message(0x10),
    ]


def test_xsens_no_ack_times_out(pty):
    driver = xsens.XsensDriver(SerialTransport(pty.path))
    with pytest.raises(SensorError, match="no acknowledgement"):
        driver._request(0x30, timeout=0.2)


def test_bno08x_index_gaps_and_orientation():
    dec = bno08x.RvcDecoder("b")
    out = []
    for i in (250, 251, 253, 254, 255, 0, 1):  # 252 lost; the index wraps
        out += dec.feed(bno08x.encode_frame(i, (9000, 0, 0), (0, 0, 1000)), 5.0)
    assert dec.stats.dropped == 1
    assert [s.device_time for s in out] == pytest.approx([0, 0.01, 0.03, 0.04, 0.05, 0.06, 0.07])
    from scipy.spatial.transform import Rotation

    rot = Rotation.from_quat(out[0].orientation)
    np.testing.assert_allclose(rot.apply([0, 0, 1]), [0, 1, 0], atol=1e-9)  # z up
    np.testing.assert_allclose(out[0].accel, [0, 0, 9.80665])


def test_arduino_header_needed_ranges_and_wraps():
    dec = arduino.LineDecoder("a")
    assert dec.feed(arduino.data_line(0, 0, (1, 2, 3)), 0.0) == []  # no ranges yet
    assert dec.stats.bytes_discarded > 0
    dec.feed(arduino.header_line("icm20948", 4, 500, 100), 0.0)
    (s,) = dec.feed(arduino.data_line(1, 0xFFFFFFF0, (8192, 0, 0), (0, 0, 6554)), 0.0)
    np.testing.assert_allclose(s.accel, [9.80665, 0, 0])
    np.testing.assert_allclose(s.gyro, [0, 0, np.radians(6554 * 500 / 32768)])
    (s2,) = dec.feed(arduino.data_line(4, 0x10, (0, 0, 0)), 0.0)  # seq gap 2, time wraps
    assert dec.stats.dropped == 2
    assert s2.device_time - s.device_time == pytest.approx(32e-6)
    assert dec.chip == "icm20948"
    # a line that is too long, a line with no $ and a lowercase checksum
    resyncs = dec.stats.resyncs
    junk = b"x" * 500 + b"\n" + b"garbage\r\n" + arduino.data_line(5, 20, (0, 0, 1)).lower()
    assert dec.feed(junk, 0.0) == []  # lowercased: the checksum no longer matches
    assert dec.stats.resyncs - resyncs == 2 and dec.stats.checksum_errors == 1
    (s3,) = dec.feed(arduino.data_line(6, 30, (0, 0, 1)), 0.0)  # and the next good line decodes
    assert s3.device_time == pytest.approx(s2.device_time + 20e-6)


def test_arduino_config_range_mismatch(pty):
    driver = arduino.ArduinoDriver(SerialTransport(pty.path), accel_range_g=8)
    driver.read(0.0)
    pty.write(ARDUINO_HEADER + arduino_sample(0)[0])
    with pytest.raises(SensorError, match="accelerometer range"):
        _read_all(driver, 1)


def test_decoders_never_raise_on_random_bytes():
    rng = random.Random(3)
    decoders = [
        witmotion.WitMotionDecoder(),
        xsens.XbusDecoder(),
        bno08x.RvcDecoder(),
        arduino.LineDecoder(),
    ]
    blob = bytes(rng.randrange(256) for _ in range(20000))
    blob += b"\xfa\xff\x36\xff\x00\x10" + os.urandom(16)  # a torn extended header at the end
    for dec in decoders:
        for k in range(0, len(blob), 97):
            dec.feed(blob[k : k + 97], 0.0)
        assert len(dec._buf) < 2100  # bounded: garbage is not kept


# ------------------------------------------------------------------ USB: a virtual pyusb device


class _Endpoint:
    def __init__(self, address: int) -> None:
        self.bEndpointAddress = address
        self.bmAttributes = 0x03  # interrupt


class _Interface(list):
    def __init__(self, number: int, cls: int, endpoints) -> None:
        super().__init__(endpoints)
        self.bInterfaceNumber = number
        self.bInterfaceClass = cls


class FakeDs4:
    """What UsbTransport needs of a ``usb.core.Device``: a DualShock 4 with an audio and a HID interface."""

    def __init__(self, reports: list[bytes]) -> None:
        self.reports = list(reports)
        self.configured = False
        self.detached: list[int] = []
        self.unplugged = False
        self.reads: list[tuple[int, int]] = []

    def get_active_configuration(self):
        import usb.core

        if not self.configured:
            raise usb.core.USBError("not configured")
        return [_Interface(0, 1, []), _Interface(3, 3, [_Endpoint(0x84), _Endpoint(0x03)])]

    def set_configuration(self) -> None:
        self.configured = True

    def is_kernel_driver_active(self, number: int) -> bool:
        return number not in self.detached

    def detach_kernel_driver(self, number: int) -> None:
        self.detached.append(number)

    def read(self, endpoint: int, size: int, timeout: int):
        import usb.core

        self.reads.append((endpoint, timeout))
        if self.unplugged:
            raise usb.core.USBError("No such device", errno=19)
        if not self.reports:
            raise usb.core.USBTimeoutError("Operation timed out", errno=110)
        return list(self.reports.pop(0))[:size]

    def write(self, endpoint: int, data: bytes, timeout: int) -> int:
        return len(data)


def test_dualshock4_over_virtual_pyusb():
    pytest.importorskip("usb")
    from sparsemocap.sensors import dualshock4 as ds4

    reports = [ds4.encode_report(c, 1000 * c, (16 * c, -16 * c, 0), (0, 8192, -4096)) for c in range(10)]
    reports.insert(3, b"\x02" + bytes(63))  # another report id: ignored
    del reports[6]  # counter 5 lost
    fake = FakeDs4(reports)
    driver = ds4.DualShock4Driver("pad", usb_device=fake)
    samples = _read_all(driver, 9)
    assert fake.configured and fake.detached == [3]
    assert {ep for ep, _ in fake.reads} == {0x84}
    assert len(samples) == 9 and driver.stats.packets == 9 and driver.stats.dropped == 1
    np.testing.assert_allclose(samples[0].accel, [0, 9.80665, -9.80665 / 2])
    np.testing.assert_allclose(samples[2].gyro, [np.radians(32 / 16.384), -np.radians(32 / 16.384), 0])
    times = [s.device_time for s in samples]
    assert times[1] - times[0] == pytest.approx(1000 * 16 / 3 * 1e-6)
    t0 = time.monotonic()
    assert driver.read(0.1) == []  # silent: returns
    assert time.monotonic() - t0 < 1.0
    fake.unplugged = True
    with pytest.raises(SensorError, match="usb:dualshock4"):
        driver.read(0.1)


def test_usb_missing_pyusb_says_what_to_install(monkeypatch):
    import builtins

    from sparsemocap.sensors.base import UsbTransport

    real_import = builtins.__import__

    def no_usb(name, *a, **k):
        if name == "usb" or name.startswith("usb."):
            raise ImportError("No module named 'usb'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_usb)
    with pytest.raises(SensorError, match=r"sparsemocap\[usb\]"):
        UsbTransport(0x054C, (0x05C4,)).read(0.0)


def test_documented_line_protocol_examples_decode():
    """The example lines in docs/sensors.md and the arduino module docstring are valid."""
    from pathlib import Path

    doc = (Path(__file__).parents[2] / "docs" / "sensors.md").read_text()
    lines = [ln.strip() for ln in doc.splitlines() if ln.strip().startswith(("$SMH,1", "$SMD,17"))]
    lines += [
        ln.strip() for ln in arduino.__doc__.splitlines() if ln.strip().startswith(("$SMH,1", "$SMD,17"))
    ]
    assert len(lines) == 4
    dec = arduino.LineDecoder("a")
    out = dec.feed(("\n".join(lines) + "\n").encode(), 0.0)
    assert dec.stats.checksum_errors == 0 and len(out) == 2


def test_euler_conversion_matches_scipy():
    from scipy.spatial.transform import Rotation

    from sparsemocap.sensors.base import euler_zyx_to_yup, zup_to_yup

    rng = np.random.default_rng(5)
    for yaw, pitch, roll in rng.uniform(-180, 180, size=(50, 3)):
        want = zup_to_yup(Rotation.from_euler("ZYX", (yaw, pitch, roll), degrees=True).as_quat())
        got = euler_zyx_to_yup(yaw, pitch, roll)
        assert abs(abs(np.dot(want, got)) - 1) < 1e-12


def test_short_counters_survive_a_long_silence():
    """BNO08x's 8-bit index and the DualShock 4's 16-bit timestamp wrap; the host clock recovers wraps."""
    from sparsemocap.sensors import dualshock4 as ds4

    dec = bno08x.RvcDecoder("b")
    (a,) = dec.feed(bno08x.encode_frame(10, (0, 0, 0), (0, 0, 1000)), 100.0)
    (b,) = dec.feed(
        bno08x.encode_frame((10 + 510) & 0xFF, (0, 0, 0), (0, 0, 1000)), 105.1
    )  # 510 frames later
    assert b.device_time - a.device_time == pytest.approx(5.1)
    assert dec.stats.dropped == 509
    pad = ds4.Ds4Decoder("p")
    tick = 16 / 3 * 1e-6
    (a,) = pad.feed(ds4.encode_report(0, 100, (0, 0, 0), (0, 0, 0)), 50.0)
    (b,) = pad.feed(
        ds4.encode_report(1, 100 + 3 * 65536 + 500, (0, 0, 0), (0, 0, 0)), 50.0 + (3 * 65536 + 500) * tick
    )
    assert b.device_time - a.device_time == pytest.approx((3 * 65536 + 500) * tick)
    (c,) = pad.feed(ds4.encode_report(2, 100 + 3 * 65536 + 1250, (0, 0, 0), (0, 0, 0)), 51.05)
    assert c.device_time - b.device_time == pytest.approx(750 * tick)  # a normal step: no wrap invented


# ------------------------------------------------------------------ properties (hypothesis)

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_ENCODERS = {
    "witmotion": (witmotion.WitMotionDecoder, witmotion_sample, b""),
    "xsens": (xsens.XbusDecoder, xsens_sample, b""),
    "bno08x": (bno08x.RvcDecoder, bno_sample, b""),
    "arduino": (arduino.LineDecoder, arduino_sample, ARDUINO_HEADER),
}


@settings(max_examples=60, deadline=None)
@given(
    name=st.sampled_from(sorted(_ENCODERS)),
    junk=st.lists(st.binary(max_size=24), min_size=6, max_size=6),
    cuts=st.lists(st.integers(min_value=1, max_value=40), min_size=1, max_size=30),
)
def test_property_good_packets_survive_any_garbage_and_any_split(name, junk, cuts):
    """Good packets separated by arbitrary bytes, fed in arbitrary pieces: every one decodes, nothing raises."""
    make, sample, preamble = _ENCODERS[name]
    packets = [sample(i) for i in range(6)]
    stream = bytearray(preamble)
    for (p, _), j in zip(packets, junk):
        stream += j + (b"\n" if name == "arduino" else b"") + p
    dec = make("dev")
    got = []
    pos, k = 0, 0
    while pos < len(stream):
        n = cuts[k % len(cuts)]
        got += dec.feed(bytes(stream[pos : pos + n]), 0.0)
        pos, k = pos + n, k + 1
    want = [tuple(np.round(e, 9)) for _, e in packets]
    it = iter(tuple(np.round(s.accel, 9)) for s in got)
    assert all(any(g == w for g in it) for w in want)


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(sorted(_ENCODERS)), blob=st.binary(max_size=600))
def test_property_decoders_accept_any_bytes(name, blob):
    make, _, _ = _ENCODERS[name]
    dec = make("dev")
    for k in range(0, len(blob), 37):
        for s in dec.feed(blob[k : k + 37], 0.0):
            assert s.accel.shape == (3,) and np.isfinite(s.time)
    from sparsemocap.sensors import dualshock4 as ds4

    ds4.Ds4Decoder().feed(blob[:64], 0.0)


def test_false_header_with_a_long_length_does_not_hold_back_packets():
    dec = xsens.XbusDecoder("x")
    junk = bytes.fromhex("FAFF36FF0700")  # "extended length 1792": garbage
    got = dec.feed(junk + xsens_sample(0)[0] + xsens_sample(1)[0], 0.0)
    assert len(got) == 2 and dec.stats.checksum_errors == 0
    # a genuinely torn packet still waits for its end
    torn = xsens_sample(2)[0]
    assert dec.feed(torn[:9], 0.0) == [] and len(dec.feed(torn[9:], 0.0)) == 1


def test_witmotion_samples_of_one_read_are_spread_in_time():
    dec = witmotion.WitMotionDecoder("w")
    acc = witmotion.encode_packet(0x51, (0, 0, 2048, 0))
    assert len(dec.feed(acc, 10.0)) == 1
    out = dec.feed(acc * 3, 10.03)  # three samples in one read, 30 ms later
    assert [s.time for s in out] == pytest.approx([10.01, 10.02, 10.03])
    out = dec.feed(acc * 2, 15.0)  # after a silence: at most 20 ms apart
    assert [s.time for s in out] == pytest.approx([14.98, 15.0])
