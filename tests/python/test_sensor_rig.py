"""The sensor rig (several devices, one frame clock), its TOML config and ``sparsemocap record``,
against simulated devices on pty pairs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("serial")

from sensor_sim import PtyDevice, StreamingDevice

from sparsemocap.errors import SensorError
from sparsemocap.sensors import arduino
from sparsemocap.sensors.config import load_config, parse_axis_map, parse_config
from sparsemocap.sensors.rig import SensorRig

ACCEL = {
    "witmotion": np.array([1.0, 9.81, -2.0]),
    "bno08x": np.array([-3.0, 0.5, 9.8]),
    "arduino": np.array([0.0, -9.81, 4.0]),
    "xsens": np.array([2.5, 2.5, 2.5]),
}


@pytest.fixture
def ptys():
    made: list[PtyDevice] = []

    def make() -> PtyDevice:
        made.append(PtyDevice())
        return made[-1]

    yield make
    for d in made:
        d.close()


def _toml(tmp_path: Path, body: str, rig: str = "timeout = 0.3\nlatency = 0.05\n") -> Path:
    path = tmp_path / "sensors.toml"
    path.write_text(f"[rig]\n{rig}\n{body}")
    return path


def _frames(rig: SensorRig, fps: float, duration: float):
    return list(rig.frames(fps, duration))


# ------------------------------------------------------------------ config


def test_config_parses_every_key(tmp_path: Path) -> None:
    path = _toml(
        tmp_path,
        """
[sensor.lwrist]
driver = "witmotion"
port = "/dev/ttyUSB0"
baud = 9600
rate_hz = 100
axis_map = "-y,x,z"
mount_euler_deg = [0, 0, 90]
mount_order = "xyz"

[sensor.rwrist]
driver = "arduino"
port = "/dev/ttyACM0"
device_id = 1
accel_range_g = 16

[sensor.lankle]
driver = "arduino"
port = "/dev/ttyACM0"
device_id = "2"

[sensor.head]
driver = "dualshock4"
""",
    )
    cfg = load_config(path)
    assert cfg.sites == ("lwrist", "rwrist", "lankle", "head")
    assert (cfg.timeout, cfg.latency) == (0.3, 0.05)
    lw = cfg.sensors[0]
    assert (lw.driver, lw.port, lw.baud, lw.options) == (
        "witmotion",
        "/dev/ttyUSB0",
        9600,
        {"rate_hz": 100.0},
    )
    # axis map then a 90° turn about z: device x -> site y -> rotated to -x
    np.testing.assert_allclose(lw.transform @ [1, 0, 0], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(lw.transform @ [0, 1, 0], [0, -1, 0], atol=1e-12)
    assert cfg.sensors[1].device_id == "1" and cfg.sensors[1].options == {"accel_range_g": 16.0}
    assert cfg.sensors[3].port_key == "usb:dualshock4"


@pytest.mark.parametrize(
    "body, match",
    [
        ('[sensor.lwrist]\ndriver = "mpu"\nport = "/dev/x"', r"\[sensor.lwrist\] driver: must be one of"),
        ('[sensor.lwrist]\ndriver = "witmotion"', r"\[sensor.lwrist\] port: the witmotion driver needs"),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\nbaud = "fast"',
            r"baud: must be an integer",
        ),
        ('[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\nspeed = 1', r"unknown key 'speed'"),
        ('[sensor.lwrist]\ndriver = "bno08x"\nport = "/dev/x"\nrate_hz = 50', r"unknown key 'rate_hz'"),
        ('[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\naxis_map = "x,x,z"', r"axis_map: .*twice"),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\naxis_map = "-x,y,z"',
            r"axis_map: .*mirror",
        ),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\naxis_map = "x,y"',
            r"axis_map: must name three",
        ),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\nmount_euler_deg = [1, 2]',
            "mount_euler_deg",
        ),
        ('[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\nmount_order = "XXY"', "mount_order"),
        ('[sensor.lwrist]\ndriver = "dualshock4"\nport = "/dev/x"', "takes no port"),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\n[sensor.rwrist]\ndriver = "witmotion"\nport = "/dev/x"',
            r"\[sensor.rwrist\] uses the same device as \[sensor.lwrist\]",
        ),
        (
            '[sensor.a]\ndriver = "arduino"\nport = "/dev/x"\ndevice_id = "1"\n[sensor.b]\ndriver = "arduino"\nport = "/dev/x"',
            r"\[sensor.b\] device_id: needed",
        ),
        (
            '[sensor.a]\ndriver = "arduino"\nport = "/dev/x"\ndevice_id = "1"\n'
            '[sensor.b]\ndriver = "witmotion"\nport = "/dev/x"\ndevice_id = "2"',
            "unknown key 'device_id'",
        ),
        (
            '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\n[rig]\nlag = 1',
            r"\[rig\] unknown key 'lag'",
        ),
        ("", r"no \[sensor.SITE\] tables"),
        ('[sensors.lwrist]\ndriver = "witmotion"', r"unknown table \[sensors\]"),
        ("[sensor.lwrist\n", "TOML syntax error"),
    ],
)
def test_config_errors_name_the_key(tmp_path: Path, body: str, match: str) -> None:
    path = tmp_path / "s.toml"
    path.write_text(body)
    with pytest.raises(SensorError, match=match) as info:
        load_config(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_config_file_errors(tmp_path: Path) -> None:
    with pytest.raises(SensorError, match="absent.toml: cannot read"):
        load_config(tmp_path / "absent.toml")
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe")
    with pytest.raises(SensorError, match="UTF-8"):
        load_config(tmp_path / "bin.toml")


def test_axis_map_matrix() -> None:
    np.testing.assert_array_equal(parse_axis_map("-y,x,z") @ [1, 2, 3], [-2, 1, 3])
    np.testing.assert_array_equal(parse_axis_map(" x , -z , y ") @ [1, 2, 3], [1, -3, 2])


# ------------------------------------------------------------------ the rig on pty devices


def _rig_config(tmp_path: Path, devices: dict[str, tuple[str, PtyDevice]], extra: str = "", **rig: float):
    body = ""
    for site, (driver, dev) in devices.items():
        body += f'[sensor.{site}]\ndriver = "{driver}"\nport = "{dev.path}"\n'
        if driver == "xsens":
            body += "configure = false\n"
        body += extra.get(site, "") if isinstance(extra, dict) else ""
    settings = "".join(f"{k} = {v}\n" for k, v in {"timeout": 0.3, "latency": 0.05, **rig}.items())
    return _toml(tmp_path, body, settings)


def _play(devices: dict[str, tuple[str, PtyDevice]], seconds: float, rate: float = 100.0, **kw) -> list:
    players = []
    for site, (driver, dev) in devices.items():
        n = int(seconds * rate)
        options = kw.get(site, {})
        players.append(StreamingDevice(dev, driver, np.tile(ACCEL[driver], (n, 1)), rate, **options))
    return players


def test_rig_several_devices_on_one_clock(tmp_path: Path, ptys) -> None:
    devices = {
        "lwrist": ("witmotion", ptys()),
        "rankle": ("bno08x", ptys()),
        "pelvis": ("arduino", ptys()),
        "chest": ("xsens", ptys()),
    }
    rig = SensorRig.from_config(_rig_config(tmp_path, devices))
    players = _play(devices, 2.5)
    with rig:
        time.sleep(0.2)  # the ports are open before the devices talk (pyserial flushes on open)
        for p in players:
            p.start()
        frames = _frames(rig, 30, 1.5)
    for p in players:
        p.stop()
    assert [round(f.time * 30) for f in frames] == list(range(45))
    late = frames[15:]  # the devices had time to start
    healthy = [f for f in late if set(f.health.values()) == {"ok"}]
    assert len(healthy) >= 0.9 * len(late), [f.health for f in late]  # a loaded machine may stall a reader
    for f in healthy:
        for i, (_site, (driver, _)) in enumerate(devices.items()):
            np.testing.assert_allclose(f.values[i], ACCEL[driver], atol=0.01)
    for f in late:
        assert f.orientations is not None and f.orientations.shape == (4, 4)
    for f in healthy:
        assert np.isfinite(f.orientations[1]).all()  # the BNO08x reports orientation
        assert np.isnan(f.orientations[2]).all()  # the Arduino board does not
    stats = rig.stats()
    assert all(s.checksum_errors == 0 and s.packets > 50 for s in stats.values())


def test_rig_drops_a_silent_sensor_and_takes_it_back(tmp_path: Path, ptys) -> None:
    devices = {"lwrist": ("witmotion", ptys()), "rwrist": ("bno08x", ptys())}
    rig = SensorRig.from_config(_rig_config(tmp_path, devices, timeout=0.2))
    # rwrist is silent from 0.5 s to 1.3 s of its stream
    players = _play(devices, 3.0, rwrist={"silent_from": 50, "silent_until": 130})
    with rig:
        time.sleep(0.2)
        t0 = time.monotonic()
        for p in players:
            p.start()
        frames = _frames(rig, 30, 2.0)
    for p in players:
        p.stop()
    health = [f.health["rwrist"] for f in frames]
    assert "dropped" in health
    first_drop = health.index("dropped")
    assert "ok" in health[first_drop:], "the sensor did not come back"
    dropped = [f for f in frames if f.health["rwrist"] == "dropped"]
    # the other sensor is unaffected (allowing a stalled reader on a loaded machine)
    assert sum(f.health["lwrist"] == "ok" for f in dropped) >= 0.8 * len(dropped)
    for f in frames:
        if f.health["rwrist"] == "dropped":
            assert np.isnan(f.values[1]).all()
        elif f.health["rwrist"] == "ok":
            np.testing.assert_allclose(f.values[1], ACCEL["bno08x"], atol=0.01)
    assert time.monotonic() - t0 < 10


def test_rig_survives_an_unplugged_sensor(tmp_path: Path, ptys) -> None:
    devices = {"lwrist": ("arduino", ptys()), "rwrist": ("witmotion", ptys())}
    rig = SensorRig.from_config(_rig_config(tmp_path, devices))
    players = _play(devices, 3.0, rwrist={"unplug_at": 60})
    with rig:
        time.sleep(0.2)
        for p in players:
            p.start()
        frames = _frames(rig, 30, 1.5)
    for p in players:
        p.stop()
    errors = [f.health["rwrist"] for f in frames if f.health["rwrist"].startswith("error")]
    assert errors and devices["rwrist"][1].path in errors[-1]
    assert sum(f.health["lwrist"] == "ok" and np.isfinite(f.values[0]).all() for f in frames[-10:]) >= 8
    assert np.isnan(frames[-1].values[1]).all()


def test_rig_axis_map_and_mount(tmp_path: Path, ptys) -> None:
    dev = ptys()
    path = _toml(
        tmp_path,
        f'[sensor.head]\ndriver = "bno08x"\nport = "{dev.path}"\naxis_map = "-y,x,z"\n'
        "mount_euler_deg = [0, 0, 180]\n",
    )
    rig = SensorRig.from_config(path)
    player = StreamingDevice(dev, "bno08x", np.tile(ACCEL["bno08x"], (200, 1)), 100.0)
    with rig:
        time.sleep(0.2)
        player.start()
        frames = _frames(rig, 30, 1.0)
    player.stop()
    x, y, z = ACCEL["bno08x"]
    np.testing.assert_allclose(frames[-1].values[0], [y, -x, z], atol=0.01)  # (-y, x, z) turned 180° about z
    # the orientation follows: world vector unchanged by the remapping
    from scipy.spatial.transform import Rotation

    world = Rotation.from_quat(frames[-1].orientations[0]).apply(frames[-1].values[0])
    # yaw = pitch = roll = 0: device axes are the Z-up world's, so world (Y-up) = (x, z, -y)
    np.testing.assert_allclose(world, [x, z, -y], atol=0.02)


def test_rig_shared_receiver_routes_by_device_id(tmp_path: Path, ptys) -> None:
    dev = ptys()
    path = _toml(
        tmp_path,
        f'[sensor.lankle]\ndriver = "arduino"\nport = "{dev.path}"\ndevice_id = "1"\n'
        f'[sensor.rankle]\ndriver = "arduino"\nport = "{dev.path}"\ndevice_id = "2"\n',
    )
    rig = SensorRig.from_config(path)
    with rig:
        time.sleep(0.2)
        stream = arduino.header_line("mpu6050", 2, 250, 100, "1") + arduino.header_line(
            "mpu6050", 4, 250, 100, "2"
        )
        for i in range(150):
            stream += arduino.data_line(i, 10_000 * i, (16384, 0, 0), device_id="1")
            stream += arduino.data_line(i, 10_000 * i + 7, (0, 8192, 0), device_id="2")
        dev.write(stream)
        # The burst holds 1.5 s of device time, mapped from its first sample
        # on: poll inside that span (a loaded machine delays the reader).
        deadline = time.monotonic() + 1.2
        while True:
            time.sleep(0.02)
            frame = rig.sample_at(time.monotonic())
            if set(frame.health.values()) == {"ok"} or time.monotonic() > deadline:
                break
    assert frame.health == {"lankle": "ok", "rankle": "ok"}
    np.testing.assert_allclose(frame.values, [[9.80665, 0, 0], [0, 9.80665, 0]], atol=1e-9)
    assert frame.orientations is None


def test_rig_frame_rate_checked(tmp_path: Path, ptys) -> None:
    rig = SensorRig.from_config(_rig_config(tmp_path, {"lwrist": ("witmotion", ptys())}))
    with pytest.raises(SensorError, match="1–10,000 Hz"):
        next(rig.frames(0.5))
    rig.close()


# ------------------------------------------------------------------ sparsemocap record


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_record_command(tmp_path: Path, ptys, capsys, suffix: str) -> None:
    from sparsemocap.cli import main
    from sparsemocap.recording import read_recording

    devices = {"lwrist": ("witmotion", ptys()), "rankle": ("arduino", ptys())}
    config = _rig_config(tmp_path, devices)
    players = _play(devices, 3.0)
    import threading

    def start_later() -> None:
        time.sleep(0.3)
        for p in players:
            p.start()

    threading.Thread(target=start_later, daemon=True).start()
    out = tmp_path / f"rec{suffix}"
    code = main(["record", "--config", str(config), "--out", str(out), "--duration", "1.5", "--quiet"])
    for p in players:
        p.stop()
    err = capsys.readouterr().err
    assert code == 0, err
    assert "wrote 45 frames" in err and "lwrist:" in err
    sig = read_recording(out)
    assert sig.sites == ("lwrist", "rankle") and sig.fps == 30 and sig.n_frames == 45
    assert sig.orientations is not None  # the WitMotion may send orientation
    np.testing.assert_allclose(sig.values[-10:, 0], np.tile(ACCEL["witmotion"], (10, 1)), atol=0.01)
    np.testing.assert_allclose(sig.values[-10:, 1], np.tile(ACCEL["arduino"], (10, 1)), atol=0.01)
    # (NaN before a device's first sample is checked by the rig tests above; here the
    # devices' start relative to the first frame depends on the machine's load)


def test_record_keeps_everything_when_a_cable_is_pulled(tmp_path: Path, ptys, capsys) -> None:
    """The recording goes on; rows up to the unplug hold the data, later rows are empty for that sensor."""
    from sparsemocap.cli import main
    from sparsemocap.recording import read_recording

    devices = {"lwrist": ("bno08x", ptys()), "rwrist": ("xsens", ptys())}
    config = _rig_config(tmp_path, devices)
    players = _play(devices, 3.0, rwrist={"unplug_at": 80})
    for p in players:
        p.start()
    out = tmp_path / "rec.csv"
    code = main(["record", "-c", str(config), "-o", str(out), "--duration", "1.6", "-q"])
    for p in players:
        p.stop()
    err = capsys.readouterr().err
    assert code == 0, err
    assert "rwrist: " in err and "at the end: error: " + devices["rwrist"][1].path in err
    sig = read_recording(out)
    good = np.isfinite(sig.values[:, 1, 0])
    assert good.sum() >= 10  # rwrist was received before the unplug …
    assert not good[-5:].any()  # … and is missing after it
    assert np.isfinite(sig.values[-5:, 0]).all()


def test_record_errors(tmp_path: Path, capsys) -> None:
    from sparsemocap.cli import main

    code = main(["record", "-c", str(tmp_path / "none.toml"), "-o", str(tmp_path / "r.csv")])
    assert code == 1 and "none.toml" in capsys.readouterr().err
    cfg = _toml(tmp_path, '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/x"\n')
    for args, match in (
        (["--fps", "0"], "1–10,000 Hz"),
        (["--duration", "-1"], "--duration"),
        (["-o", str(tmp_path / "r.txt")], ".csv or .npz"),
        (["-o", str(tmp_path / "no" / "r.csv")], "does not exist"),
    ):
        argv = ["record", "-c", str(cfg), "-o", str(tmp_path / "r.csv"), *args]
        assert main(argv) == 1
        assert match in capsys.readouterr().err


def test_record_stops_when_no_port_opens(tmp_path: Path, capsys) -> None:
    from sparsemocap.cli import main

    cfg = _toml(tmp_path, '[sensor.lwrist]\ndriver = "witmotion"\nport = "/dev/no-such-port-smc"\n')
    out = tmp_path / "r.csv"
    t0 = time.monotonic()
    assert main(["record", "-c", str(cfg), "-o", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "no sensor could be read" in err and "/dev/no-such-port-smc" in err
    assert time.monotonic() - t0 < 20
    assert out.exists()  # the header and the empty rows stay: nothing is deleted


def test_record_config_parse_is_pure() -> None:
    cfg = parse_config({"sensor": {"lwrist": {"driver": "bno08x", "port": "/dev/ttyS0"}}})
    assert cfg.sites == ("lwrist",) and cfg.sensors[0].baud == 115200


def test_example_config_is_valid() -> None:
    cfg = load_config(Path(__file__).parents[2] / "examples" / "sensors" / "sensors.toml")
    assert cfg.sites == ("lwrist", "rwrist", "lankle", "rankle")
    assert [s.device_id for s in cfg.sensors] == [None, None, "1", "2"]


def test_rig_slow_consumer_skips_with_max_lag(tmp_path: Path, ptys) -> None:
    rig = SensorRig.from_config(_rig_config(tmp_path, {"lwrist": ("witmotion", ptys())}))
    with rig:
        seen = []
        for f in rig.frames(30, 1.5, max_lag=0.2):
            seen.append(round(f.time * 30))
            if len(seen) == 3:
                time.sleep(0.6)  # a consumer that stalls
    assert rig.skipped_frames >= 10
    assert seen == sorted(seen) and len(seen) + rig.skipped_frames >= 44
    assert seen[3] - seen[2] > 1


def test_record_ctrl_c_keeps_every_row(tmp_path: Path, ptys) -> None:
    """SIGINT (Ctrl-C) ends a recording cleanly: exit 0, every row already written is readable."""
    import signal
    import subprocess
    import sys

    from sparsemocap.recording import read_recording

    dev = ptys()
    config = _toml(tmp_path, f'[sensor.lwrist]\ndriver = "bno08x"\nport = "{dev.path}"\n')
    out = tmp_path / "rec.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sparsemocap", "record", "-c", str(config), "-o", str(out), "-q"],
        stderr=subprocess.PIPE,
        text=True,
    )
    player = StreamingDevice(dev, "bno08x", np.tile(ACCEL["bno08x"], (6000, 1)), 100.0)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait until the recorder has opened the port and written rows
            if out.exists() and out.read_text().count("\n") > 20:
                break
            time.sleep(0.1)
        player.start()
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=30)[1]
    finally:
        player.stop()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "(interrupted)" in err
    sig = read_recording(out)
    assert sig.n_frames > 20
    got = np.isfinite(sig.values[:, 0, 0])
    assert got.sum() >= 10  # the second of data before Ctrl-C is in the file
    np.testing.assert_allclose(sig.values[got, 0], np.tile(ACCEL["bno08x"], (got.sum(), 1)), atol=0.01)
