"""The sensor recording format: round trips and every refusal."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sparsemocap.errors import MocapFormatError, SensorError
from sparsemocap.recording import read_recording, write_recording
from sparsemocap.virtual_sensors import SensorSignals


def sample(
    n: int = 7, sites: tuple[str, ...] = ("lwrist", "rankle"), kind: str = "specific_force", fps: float = 30.0
) -> SensorSignals:
    rng = np.random.default_rng(0)
    values = rng.normal(size=(n, len(sites), 3)) * 5 + [0, 9.81, 0]
    values[2, 0, 1] = np.nan  # a missing sample
    return SensorSignals(
        np.arange(n) / fps,
        values,
        sites,
        fps,
        kind,
        source="HDM_bd_x_001_120.amc",
        metadata={"step": "4", "noise": "mpu6050"},
    )


def assert_same(a: SensorSignals, b: SensorSignals) -> None:
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.values, b.values)  # NaN == NaN for this helper
    assert (a.sites, a.fps, a.kind, a.source, a.metadata) == (b.sites, b.fps, b.kind, b.source, b.metadata)


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
@pytest.mark.parametrize("kind", ["specific_force", "free"])
def test_round_trip(tmp_path: Path, suffix: str, kind: str) -> None:
    sig = sample(kind=kind)
    path = write_recording(tmp_path / f"rec{suffix}", sig)
    assert_same(read_recording(path), sig)


def test_odd_rate_round_trips_exactly(tmp_path: Path) -> None:
    sig = sample(fps=1 / 0.0333333)  # a BVH "Frame Time: 0.0333333"
    assert read_recording(write_recording(tmp_path / "r.csv", sig)).fps == sig.fps


def test_csv_layout(tmp_path: Path) -> None:
    path = write_recording(tmp_path / "rec.csv", sample(n=3))
    lines = path.read_text().splitlines()
    assert lines[:4] == ["# sparsemocap-recording 1", "# fps: 30", "# kind: specific_force", "# units: m/s^2"]
    assert lines[4] == "# source: HDM_bd_x_001_120.amc"
    assert lines[7] == "time,lwrist_x,lwrist_y,lwrist_z,rankle_x,rankle_y,rankle_z"
    assert len(lines) == 8 + 3
    assert lines[8].startswith("0.0,")
    assert ",," in lines[10]  # the missing sample is an empty field


HEADER = "# sparsemocap-recording 1\n# fps: 100\n# kind: specific_force\n# units: m/s^2\n"
COLUMNS = "time,a_x,a_y,a_z\n"


def write(tmp_path: Path, text: str, name: str = "r.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_handwritten_csv_with_nan_and_crlf(tmp_path: Path) -> None:
    text = HEADER + "# device: mpu6050 on strap 3\n" + COLUMNS + "0,1,2,3\n0.01,nan,NaN,\n0.02,4,5,6\n\n"
    path = tmp_path / "r.csv"
    path.write_bytes(text.replace("\n", "\r\n").encode())
    sig = read_recording(path)
    assert sig.sites == ("a",) and sig.fps == 100.0 and sig.n_frames == 3
    assert np.isnan(sig.values[1]).all()
    np.testing.assert_array_equal(sig.values[2, 0], [4, 5, 6])
    assert sig.metadata == {"device": "mpu6050 on strap 3"} and sig.source == ""


@pytest.mark.parametrize(
    "text, line, match",
    [
        ("", 1, "not a sensor recording"),
        ("time,a_x,a_y,a_z\n0,1,2,3\n", 1, "not a sensor recording"),
        ("# sparsemocap-recording 2\n# fps: 1\n", 1, "unknown recording format version '2'"),
        ("# sparsemocap-recording 1\n# kind: free\n# units: m/s^2\n" + COLUMNS, 4, "lacks '# fps"),
        (HEADER.replace("# kind: specific_force\n", "# kind specific_force\n"), 3, "# key: value"),
        (HEADER + "# fps: 30\n" + COLUMNS, 5, "given twice"),
        (HEADER, 5, "column row is missing"),
        (HEADER + "time,a_x,a_y\n", 5, "column row"),
        (HEADER + "t,a_x,a_y,a_z\n", 5, "column row"),
        (HEADER + "time,a_x,a_z,a_y\n", 5, "a_x,a_y,a_z"),
        (HEADER + "time,a_x,a_y,a_z,a_x,a_y,a_z\n", 5, "appears twice"),
        (HEADER + COLUMNS, 6, "no samples"),
        (HEADER + COLUMNS + "0,1,2,3\n0.1,1,2\n", 7, "expected 4 columns, got 3"),
        (HEADER + COLUMNS + "0,1,2,3\n0.1,1,2,3,4\n", 7, "expected 4 columns, got 5"),
        (HEADER + COLUMNS + "0,1,x,3\n", 6, "column 3: not a number: 'x'"),
        (HEADER + COLUMNS + "0,1,inf,3\n", 6, "finite"),
        (HEADER + COLUMNS + "0,1,2,3\n0,1,2,3\n", 7, "does not increase"),
        (HEADER + COLUMNS + "0.2,1,2,3\n0.1,1,2,3\n", 7, "does not increase"),
        (HEADER + COLUMNS + ",1,2,3\n", 6, "time may not be missing"),
        (HEADER + COLUMNS + "0,1,2,3\n\n0.1,1,2,3\n", 7, "blank line"),
        (HEADER + COLUMNS + "0,1,2,3\n# late\n", 7, "comment lines"),
        (HEADER + COLUMNS + "0,1,2,3\n0.01,1,2", 7, "expected 4 columns"),  # truncated mid-row
    ],
)
def test_csv_errors_name_file_and_line(tmp_path: Path, text: str, line: int, match: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(MocapFormatError, match=match) as info:
        read_recording(path)
    assert info.value.path == str(path)
    assert info.value.line == line
    assert str(info.value).startswith(f"{path}:{line}: ")


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("fps", "-30", "fps must be a positive"),
        ("fps", "fast", "fps must be a positive"),
        ("kind", "gyro", "kind must be one of"),
        ("units", "g", "units must be"),
    ],
)
def test_csv_bad_header_values(tmp_path: Path, field: str, value: str, match: str) -> None:
    text = HEADER.replace(
        f"# {field}: " + {"fps": "100", "kind": "specific_force", "units": "m/s^2"}[field],
        f"# {field}: {value}",
    )
    with pytest.raises(MocapFormatError, match=match):
        read_recording(write(tmp_path, text + COLUMNS + "0,1,2,3\n"))


def test_csv_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "r.csv"
    path.write_bytes(HEADER.encode() + b"\xff\xfe\n")
    with pytest.raises(MocapFormatError, match="UTF-8"):
        read_recording(path)


def test_every_truncation_of_a_csv_fails_cleanly_or_reads_a_prefix(tmp_path: Path) -> None:
    full = write_recording(tmp_path / "full.csv", sample(n=4)).read_bytes()
    path = tmp_path / "cut.csv"
    for k in range(len(full)):
        path.write_bytes(full[:k])
        try:
            sig = read_recording(path)
        except MocapFormatError:
            continue
        assert 1 <= sig.n_frames <= 4  # a cut exactly after a row, or inside the last number


def _npz(path: Path, **override: object) -> Path:
    sig = sample()
    arrays = dict(
        times=sig.times,
        values=sig.values,
        sites=np.array(sig.sites),
        fps=np.float64(30),
        kind=np.array("free"),
        units=np.array("m/s^2"),
        source=np.array(""),
        format_version=np.int64(1),
        metadata=np.array("{}"),
    )
    arrays.update(override)
    arrays = {k: v for k, v in arrays.items() if v is not None}
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize(
    "override, match",
    [
        ({"format_version": np.int64(2)}, "unknown recording format version 2"),
        ({"format_version": None}, "lacks array.*format_version"),
        ({"values": np.zeros((7, 3, 3))}, "shapes do not agree"),
        ({"values": np.zeros((7, 2, 3), dtype=np.int64)}, "float arrays"),
        ({"times": np.zeros(7)}, "does not increase"),
        ({"times": np.array([0, 1, 2, np.inf, 4, 5, 6.0])}, "finite"),
        ({"units": np.array("g")}, "units"),
        ({"kind": np.array("gyro")}, "kind"),
        ({"fps": np.float64(0)}, "rate"),
        ({"fps": np.array([30.0])}, "scalar"),
        ({"metadata": np.array("[1]")}, "JSON object"),
        ({"sites": np.array(["a", "a"])}, "repeat"),
    ],
)
def test_npz_errors(tmp_path: Path, override: dict, match: str) -> None:
    path = _npz(tmp_path / "r.npz", **override)
    with pytest.raises(MocapFormatError, match=match) as info:
        read_recording(path)
    assert info.value.path == str(path)


def test_npz_valid_fixture_reads(tmp_path: Path) -> None:
    assert read_recording(_npz(tmp_path / "r.npz")).kind == "free"


def test_npz_object_arrays_are_refused(tmp_path: Path) -> None:
    path = _npz(tmp_path / "r.npz", sites=np.array(["lwrist", None], dtype=object))
    with pytest.raises(MocapFormatError, match="not a readable NPZ"):
        read_recording(path)


def test_truncated_and_garbage_npz(tmp_path: Path) -> None:
    full = write_recording(tmp_path / "full.npz", sample()).read_bytes()
    path = tmp_path / "cut.npz"
    for k in (0, 10, len(full) // 2, len(full) - 1):
        path.write_bytes(full[:k])
        with pytest.raises(MocapFormatError):
            read_recording(path)
    path.write_bytes(b"PK\x03\x04" + b"\x00" * 100)
    with pytest.raises(MocapFormatError):
        read_recording(path)


def test_suffix_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(SensorError, match=r"\.csv or \.npz"):
        write_recording(tmp_path / "rec.txt", sample())
    with pytest.raises(SensorError, match=r"\.csv or \.npz"):
        read_recording(tmp_path / "rec.json")
    with pytest.raises(MocapFormatError, match="cannot read"):
        read_recording(tmp_path / "absent.csv")
    with pytest.raises(SensorError, match="cannot write"):
        write_recording(tmp_path / "no" / "such" / "dir.csv", sample())


def test_unwritable_metadata_is_refused(tmp_path: Path) -> None:
    sig = sample()
    sig.metadata["fps"] = "31"
    with pytest.raises(SensorError, match="metadata"):
        write_recording(tmp_path / "r.csv", sig)
    sig = sample()
    sig.metadata["note"] = "two\nlines"
    with pytest.raises(SensorError, match="metadata"):
        write_recording(tmp_path / "r.csv", sig)
    with pytest.raises(SensorError, match="column"):
        write_recording(tmp_path / "r.csv", SensorSignals([0.0], np.zeros((1, 1, 3)), ("a-b",), 30.0))


def test_large_recording_round_trip(tmp_path: Path) -> None:
    sig = sample(n=6000, sites=("lwrist", "rwrist", "lankle", "rankle"))
    path = write_recording(tmp_path / "big.csv", sig)
    back = read_recording(path)
    assert_same(back, sig)


# ------------------------------------------------------------------ orientation columns


def with_orientation(n: int = 7) -> SensorSignals:
    from scipy.spatial.transform import Rotation

    sig = sample(n=n)
    quats = Rotation.random(n * 2, random_state=1).as_quat().reshape(n, 2, 4)
    quats[n // 2, 1] = np.nan  # orientation unknown for one sample
    sig.orientations = quats
    return sig


@pytest.mark.parametrize("suffix", [".csv", ".npz"])
def test_orientation_round_trip(tmp_path: Path, suffix: str) -> None:
    sig = with_orientation()
    back = read_recording(write_recording(tmp_path / f"r{suffix}", sig))
    assert_same(back, sig)
    np.testing.assert_array_equal(back.orientations, sig.orientations)
    assert "orientation" not in back.metadata
    assert back.select(["rankle"]).orientations.shape == (7, 1, 4)


def test_orientation_csv_layout(tmp_path: Path) -> None:
    lines = write_recording(tmp_path / "r.csv", with_orientation(3)).read_text().splitlines()
    assert "# orientation: sensor_to_world" in lines
    cols = next(line for line in lines if line.startswith("time,")).split(",")
    assert cols[7:] == [f"{s}_{a}" for s in ("lwrist", "rankle") for a in ("qx", "qy", "qz", "qw")]


@pytest.mark.parametrize(
    "header, columns, match",
    [
        ("# orientation: world_to_sensor\n", COLUMNS, "orientation must be 'sensor_to_world'"),
        ("# orientation: sensor_to_world\n", COLUMNS, "followed by a_qx,a_qy,a_qz,a_qw"),
        ("", "time,a_x,a_y,a_z,a_qx,a_qy,a_qz,a_qw\n", "need the header line"),
        ("# orientation: sensor_to_world\n", "time,a_x,a_y,a_z,a_qy,a_qx,a_qz,a_qw\n", "followed by"),
    ],
)
def test_orientation_csv_errors(tmp_path: Path, header: str, columns: str, match: str) -> None:
    with pytest.raises(MocapFormatError, match=match):
        read_recording(write(tmp_path, HEADER + header + columns + "0,1,2,3,0,0,0,1\n"))


def test_orientation_shape_checked(tmp_path: Path) -> None:
    with pytest.raises(SensorError, match="orientations must have shape"):
        SensorSignals([0.0], np.zeros((1, 1, 3)), ("a",), 30.0, orientations=np.zeros((1, 2, 4)))
    path = _npz(tmp_path / "r.npz", orientations=np.zeros((7, 2, 3)))
    with pytest.raises(MocapFormatError, match="orientations"):
        read_recording(path)


def test_recording_writer_streams_and_flushes(tmp_path: Path) -> None:
    from sparsemocap.recording import RecordingWriter

    path = tmp_path / "live.csv"
    out = RecordingWriter(path, ("lwrist", "rankle"), 30, orientation=True, metadata={"device": "rig"})
    out.write(0.0, np.ones((2, 3)), np.tile([0.0, 0, 0, 1], (2, 1)))
    out.write(1 / 30, np.full((2, 3), np.nan))  # a frame with nothing known
    # not closed yet (a process killed now): both rows are already on disk
    sig = read_recording(path)
    assert sig.n_frames == 2 and np.isnan(sig.values[1]).all() and np.isnan(sig.orientations[1]).all()
    np.testing.assert_array_equal(sig.orientations[0, 1], [0, 0, 0, 1])
    with pytest.raises(SensorError, match="does not increase"):
        out.write(0.0, np.ones((2, 3)))
    with pytest.raises(SensorError, match=r"shape \[2, 3\]"):
        out.write(1.0, np.ones((3, 3)))
    out.close()
    with pytest.raises(SensorError, match="closed"):
        out.write(2.0, np.ones((2, 3)))
    with pytest.raises(SensorError, match="1–10,000 Hz"):
        RecordingWriter(tmp_path / "x.csv", ("a",), 0.5)


# ------------------------------------------------------------------ issue 13: rates, clocks, NPZ


@pytest.mark.parametrize("fps", ["1e-6", "0.05", "1e9", "20000"])
def test_fps_outside_the_sane_range_is_refused(tmp_path: Path, fps: str) -> None:
    text = HEADER.replace("# fps: 100", f"# fps: {fps}") + COLUMNS + "0,1,2,3\n"
    with pytest.raises(MocapFormatError, match="outside the supported 1–10,000 Hz") as info:
        read_recording(write(tmp_path, text))
    assert fps in str(info.value) and str(tmp_path) in str(info.value)
    with pytest.raises(MocapFormatError, match="1–10,000 Hz"):
        read_recording(_npz(tmp_path / "r.npz", fps=np.float64(float(fps))))


def test_the_time_column_is_the_truth(tmp_path: Path) -> None:
    from sparsemocap.recording import RecordingRateWarning

    rows = "".join(f"{k / 30!r},1,2,3\n" for k in range(35))
    with pytest.warns(
        RecordingRateWarning, match=r"header fps 100 disagrees.*0.0333333 s = 30 Hz\); using 30 Hz"
    ):
        assert read_recording(write(tmp_path, HEADER + COLUMNS + rows)).fps == 30
    sig = sample()
    sig.fps = 60.0  # NPZ: the same check
    path = tmp_path / "r.npz"
    write_recording(path, sig)
    with pytest.warns(RecordingRateWarning, match="header fps 60 disagrees"):
        assert read_recording(path).fps == 30
    # times in milliseconds: a measured 0.03 Hz is refused
    rows = "".join(f"{k * 33.3!r},1,2,3\n" for k in range(35))
    with pytest.raises(MocapFormatError, match=r"median step is 33.3 s.*are the times in seconds"):
        read_recording(write(tmp_path, HEADER.replace("100", "30") + COLUMNS + rows))


def test_jitter_is_accepted_and_gaps_are_reported(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    times = np.arange(40) / 100 + rng.uniform(-0.001, 0.001, 40)
    rows = "".join(f"{float(t)!r},1,2,3\n" for t in times)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert read_recording(write(tmp_path, HEADER + COLUMNS + rows)).n_frames == 40
    times[20:] += 1000.0  # a 1,000-second jump
    rows = "".join(f"{float(t)!r},1,2,3\n" for t in times)
    from sparsemocap.recording import RecordingGapWarning

    with pytest.warns(RecordingGapWarning, match=r"1 gap.*1000.0\d* s before line 26") as rec:
        read_recording(write(tmp_path, HEADER + COLUMNS + rows))
    assert str(tmp_path) in str(rec[0].message)


def test_float32_overflow_is_named(tmp_path: Path) -> None:
    with pytest.raises(MocapFormatError, match=r"1e39 is finite but beyond the float32 range"):
        read_recording(write(tmp_path, HEADER + COLUMNS + "0,1,1e39,3\n"))
    values = sample().values
    values[0, 0, 0] = 1e39
    with pytest.raises(MocapFormatError, match="beyond the float32 range"):
        read_recording(_npz(tmp_path / "r.npz", values=values))


@pytest.mark.parametrize("bad", [np.inf, -np.inf])
def test_npz_infinite_values_are_refused(tmp_path: Path, bad: float) -> None:
    values = sample().values
    values[1, 1, 2] = bad
    with pytest.raises(MocapFormatError, match="±inf"):
        read_recording(_npz(tmp_path / "r.npz", values=values))


def _patch_zip(path: Path, edit) -> Path:
    """Apply ``edit(bytearray, offset of each local header)`` to an NPZ file."""
    raw = bytearray(path.read_bytes())
    offsets = [i for i in range(len(raw) - 4) if raw[i : i + 4] == b"PK\x03\x04"]
    central = [i for i in range(len(raw) - 4) if raw[i : i + 4] == b"PK\x01\x02"]
    edit(raw, offsets, central)
    path.write_bytes(bytes(raw))
    return path


def test_npz_unsupported_zip_version_and_encryption(tmp_path: Path) -> None:
    import struct

    def version(raw, local, central):
        for c in central:
            struct.pack_into("<H", raw, c + 6, 99)  # version needed to extract: 9.9

    def method(raw, local, central):
        for o in local:
            struct.pack_into("<H", raw, o + 8, 99)  # an unknown compression method
        for c in central:
            struct.pack_into("<H", raw, c + 10, 99)

    def encrypted(raw, local, central):
        for o in local:
            raw[o + 6] |= 0x01  # general purpose flag bit 0: encrypted
        for c in central:
            raw[c + 8] |= 0x01

    for edit in (version, method, encrypted):
        path = _patch_zip(write_recording(tmp_path / "r.npz", sample()), edit)
        with pytest.raises(MocapFormatError, match="not a readable NPZ recording") as info:
            read_recording(path)
        assert str(info.value).count("\n") == 0 and info.value.path == str(path)
