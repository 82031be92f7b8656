"""The C++ example ``examples/cpp/reconstruct_stream`` against the Python binding.

The example is built from this source tree (the top-level CMake project with
``SPARSEMOCAP_BUILD_EXAMPLES=ON``, only its target) in a temporary build
directory, or taken from ``$SPARSEMOCAP_RECONSTRUCT_STREAM`` when that names a
built program.  It runs on a database built from the synthetic fixtures and
on recordings written with :func:`sparsemocap.recording.write_recording`;
its best path per frame must equal the one of ``_core.KdTree`` +
``_core.NeighbourhoodGraph`` driven the same way (same k, window, max_step,
missing samples held), and its CSV errors must equal the Python reader's.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap import _core
from sparsemocap.database import MotionDatabase, build_database
from sparsemocap.errors import MocapFormatError
from sparsemocap.recording import read_recording, write_recording
from sparsemocap.virtual_sensors import SensorSignals

REPO = Path(__file__).resolve().parents[2]
SENSORS = ("lwrist", "rwrist", "lankle", "rankle")


# ----------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def example(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reconstruct_stream program (built once per module)."""
    given = os.environ.get("SPARSEMOCAP_RECONSTRUCT_STREAM")
    if given:
        path = Path(given)
        assert path.is_file(), f"SPARSEMOCAP_RECONSTRUCT_STREAM={given} is not a file"
        return path
    cmake = shutil.which("cmake")
    if cmake is None:
        pytest.skip("cmake is not installed: cannot build the C++ example")
    build = tmp_path_factory.mktemp("example-build")
    # -O1: half the compile time of Release; IEEE arithmetic either way (no
    # fast-math), so the results equal those of the Release Python module.
    configure = [
        cmake,
        "-S",
        str(REPO),
        "-B",
        str(build),
        "-DCMAKE_BUILD_TYPE=None",
        "-DCMAKE_CXX_FLAGS=-O1",
        "-DSPARSEMOCAP_BUILD_EXAMPLES=ON",
        "-DSPARSEMOCAP_BUILD_TESTS=OFF",
        "-DSPARSEMOCAP_BUILD_PYTHON=OFF",
        "-DSPARSEMOCAP_INSTALL=OFF",
        "-DSPARSEMOCAP_ALLOW_DOWNLOADS=" + os.environ.get("SPARSEMOCAP_ALLOW_DOWNLOADS", "OFF"),
    ]
    if shutil.which("ninja"):
        configure += ["-G", "Ninja"]
    env = {k: v for k, v in os.environ.items() if k != "SKBUILD"}
    done = subprocess.run(configure, capture_output=True, text=True, env=env, timeout=300)
    if done.returncode != 0:
        log = done.stdout + done.stderr
        if "nanoflann not found" in log or "No CMAKE_CXX_COMPILER could be found" in log:
            pytest.skip("the C++ toolchain or nanoflann is missing: cannot build the C++ example")
        pytest.fail(f"configuring the C++ example failed:\n{log}")
    done = subprocess.run(
        [cmake, "--build", str(build), "--target", "reconstruct_stream"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert done.returncode == 0, f"building the C++ example failed:\n{done.stdout}{done.stderr}"
    exe = build / "examples" / "cpp" / "reconstruct_stream"
    assert exe.is_file(), f"{exe} was not built"
    return exe


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> MotionDatabase:
    root = tmp_path_factory.mktemp("corpus")
    write_performer(root, "aa", "walk", takes=2, n_frames=240)
    write_performer(root, "bb", "walk", takes=2, n_frames=200, scale=1.05)
    return build_database([root], tmp_path_factory.mktemp("db") / "db")


def _clip_signals(db: MotionDatabase, clip: int, frames: slice = slice(None)) -> np.ndarray:
    c = db.clips[clip]
    idx = db.site_indices(SENSORS)
    return np.array(db.accelerations[c.start : c.start + c.length][frames][:, idx], dtype=np.float64)


def _signals(db: MotionDatabase, values: np.ndarray) -> SensorSignals:
    return SensorSignals(np.arange(len(values)) / db.fps, values, SENSORS, db.fps)


# ----------------------------------------------------------------- helpers


@dataclass
class Row:
    frame: int
    time: float
    cost: float
    length: int
    temporal: int
    reconstructed: int
    db_frame: int
    clip_frame: int
    clip: str


def run(example: Path, *args: str | Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(example), *map(str, args)], capture_output=True, text=True, timeout=120)


def parse(stdout: str) -> tuple[list[Row | None], dict[str, float]]:
    """Frame lines (None for a frame that waited for a first sample) and the graph stats."""
    rows: list[Row | None] = []
    stats: dict[str, float] = {}
    for line in stdout.splitlines():
        if line.startswith("# graph stats:"):
            stats = {k: float(v) for k, v in (kv.split("=") for kv in line.split(":", 1)[1].split())}
        if line.startswith("#"):
            continue
        f = line.split(maxsplit=8)
        assert len(f) == 9, line
        if f[2] == "-":
            assert int(f[0]) == len(rows) and set(f[2:]) == {"-"}, line
            rows.append(None)
            continue
        row = Row(
            int(f[0]), float(f[1]), float(f[2]), int(f[3]), int(f[4]), int(f[5]), int(f[6]), int(f[7]), f[8]
        )
        assert row.frame == len(rows), line
        rows.append(row)
    return rows, stats


def python_paths(
    db: MotionDatabase,
    csv: Path,
    sensors: tuple[str, ...],
    k: int,
    window: int,
    max_step: int,
    reconstruct: bool,
) -> tuple[list[object | None], dict]:
    """The best path of every frame from the Python binding, driven as the example does."""
    rec = read_recording(csv)
    values = rec.select(list(sensors)).values
    tree = _core.KdTree(db.features(list(sensors)))
    graph = _core.NeighbourhoodGraph(
        db.clip_index,
        db.site_positions,
        db.site_orientations,
        db.root_velocity,
        db.root_height,
        db.root_yaw_rate,
        db.fps,
        db.site_indices(sensors),
        window=window,
        max_step=max_step,
        reconstruct=reconstruct,
    )
    last: list[np.ndarray | None] = [None] * len(sensors)
    best: list[object | None] = []
    for frame in values:
        for s, v in enumerate(frame):
            if np.all(np.isfinite(v)):
                last[s] = v  # a missing sample holds the last good one
        if any(v is None for v in last):
            best.append(None)
            continue
        query = np.concatenate(last).astype(np.float32)
        indices, distances = tree.query(query, k)
        best.append(graph.push(indices, distances, query)[0])
    return best, graph.stats


# ----------------------------------------------------------------- tests


def test_usage_and_argument_errors(example: Path) -> None:
    done = run(example)
    assert done.returncode == 2
    assert done.stderr.startswith("usage: reconstruct_stream DB_DIR RECORDING.csv") and not done.stdout
    done = run(example, "--help")
    assert done.returncode == 0 and "--no-accel-reconstruction" in done.stdout
    for args, message in [
        (("db", "rec.csv", "--k", "0"), "--k needs an integer >= 1, got '0'"),
        (("db", "rec.csv", "--window", "1"), "--window needs an integer >= 2"),
        (("db", "rec.csv", "--k"), "--k needs a value"),
        (("db",), "expected DB_DIR and RECORDING.csv, got 1 argument(s)"),
        (("db", "rec.csv", "--sensors", "a,a"), "sensor 'a' is given twice"),
        (("db", "rec.csv", "--frob"), "unknown option '--frob'"),
    ]:
        done = run(example, *args)
        assert done.returncode == 2, args
        assert message in done.stderr, (args, done.stderr)


def test_missing_database(example: Path, tmp_path: Path) -> None:
    done = run(example, tmp_path / "nothing", tmp_path / "rec.csv")
    assert done.returncode == 1
    assert done.stderr.startswith("reconstruct_stream: error: ") and str(tmp_path / "nothing") in done.stderr


@pytest.mark.parametrize(
    "sensors, k, window, max_step, reconstruct",
    [
        (None, 16, 8, 2, True),
        (("lankle", "lwrist"), 32, 4, 1, True),
        (None, 24, 6, 3, False),
    ],
)
def test_best_paths_equal_the_python_graph(
    example: Path,
    db: MotionDatabase,
    tmp_path: Path,
    sensors: tuple[str, ...] | None,
    k: int,
    window: int,
    max_step: int,
    reconstruct: bool,
) -> None:
    # a jump between two clips (needs reconstruction edges) with missing samples
    values = np.concatenate([_clip_signals(db, 0, slice(0, 30)), _clip_signals(db, 3, slice(10, 40))])
    values[0:2, 2] = np.nan  # lankle waits for its first sample
    values[12:15, 1] = np.nan  # rwrist held for 3 frames
    values[40, 0, 1] = np.nan  # one lwrist component missing: the whole sample is held
    csv = write_recording(tmp_path / "jump.csv", _signals(db, values))
    args = ["--k", str(k), "--window", str(window), "--max-step", str(max_step)]
    if sensors is not None:
        args += ["--sensors", ",".join(sensors)]
    if not reconstruct:
        args.append("--no-accel-reconstruction")
    done = run(example, db.path, csv, *args)
    assert done.returncode == 0, done.stderr
    rows, stats = parse(done.stdout)

    used = SENSORS if sensors is None else sensors
    expected, py_stats = python_paths(db, csv, used, k, window, max_step, reconstruct)
    assert len(rows) == len(expected) == len(values)
    for t, (row, path) in enumerate(zip(rows, expected)):
        assert (row is None) == (path is None), t
        if row is None:
            continue
        assert row.db_frame == path.nodes[-1], t
        assert (row.length, row.temporal, row.reconstructed) == (
            path.length,
            path.n_temporal,
            path.n_reconstructed,
        ), t
        assert row.cost == pytest.approx(path.cost, rel=1e-6, abs=1e-9), t
        assert row.time == pytest.approx(t / db.fps, abs=1e-6)
        clip = db.clips[int(db.clip_index[row.db_frame])]
        assert row.clip == clip.name and row.clip_frame == row.db_frame - clip.start
    for key in (
        "frames",
        "reconstructed_frames",
        "reconstructed_paths",
        "reconstructed_path_edges",
        "reconstructed_edges",
        "frames_reaching_min_path",
    ):
        assert stats[key] == py_stats[key], key
    assert stats["ratio"] == pytest.approx(py_stats["ratio"], abs=1e-6)
    if reconstruct:
        assert stats["reconstructed_edges"] > 0
    else:
        assert stats["reconstructed_frames"] == 0
    skipped = sum(r is None for r in rows)
    assert skipped == (2 if "lankle" in used else 0)
    assert f"waiting for a first sample {skipped})" in done.stdout
    assert "# time per frame (k-NN search + graph): median " in done.stdout


def test_replaying_a_clip_follows_it(example: Path, db: MotionDatabase, tmp_path: Path) -> None:
    c = db.clips[2]
    csv = write_recording(tmp_path / "replay.csv", _signals(db, _clip_signals(db, 2)))
    done = run(example, db.path, csv, "--k", "16")
    assert done.returncode == 0, done.stderr
    rows, stats = parse(done.stdout)
    assert len(rows) == c.length and stats["frames"] == c.length
    for row in rows[8:]:  # once the window has filled
        assert row is not None
        assert (row.db_frame, row.clip, row.clip_frame) == (c.start + row.frame, c.name, row.frame)
        assert row.length == 8 and row.reconstructed == 0 and row.cost == 0.0


def test_recording_sensors_the_database_lacks_are_ignored(
    example: Path, db: MotionDatabase, tmp_path: Path
) -> None:
    values = _clip_signals(db, 1)
    extra = np.concatenate([values, np.zeros((len(values), 1, 3))], axis=1)
    signals = SensorSignals(np.arange(len(values)) / db.fps, extra, SENSORS + ("glove",), db.fps)
    csv = write_recording(tmp_path / "extra.csv", signals)
    done = run(example, db.path, csv, "--k", "8")
    assert done.returncode == 0, done.stderr
    assert "# sensors: lwrist,rwrist,lankle,rankle;" in done.stdout
    done = run(example, db.path, csv, "--k", "8", "--sensors", "lwrist,glove")
    assert done.returncode == 1 and "the database has no site glove" in done.stderr


def test_free_acceleration_recordings_are_refused(example: Path, db: MotionDatabase, tmp_path: Path) -> None:
    signals = _signals(db, _clip_signals(db, 1))
    signals.kind = "free"
    csv = write_recording(tmp_path / "free.csv", signals)
    done = run(example, db.path, csv, "--k", "8")
    assert done.returncode == 1 and "holds 'free' signals" in done.stderr


GOOD = "# sparsemocap-recording 1\n# fps: 30\n# kind: specific_force\n# units: m/s^2\n"
COLS = "time,lwrist_x,lwrist_y,lwrist_z\n"


@pytest.mark.parametrize(
    "text",
    [
        "time,lwrist_x\n",
        "# sparsemocap-recording 2\n",
        GOOD.replace("# fps: 30\n", "# fps 30\n") + COLS + "0,1,2,3\n",
        GOOD + "# fps: 31\n" + COLS,
        GOOD.replace("30", "-2") + COLS + "0,1,2,3\n",
        GOOD.replace("m/s^2", "g") + COLS + "0,1,2,3\n",
        GOOD,
        GOOD + "time,lwrist_x,lwrist_y,lwrist_w\n0,1,2,3\n",
        GOOD + "time,a_x,a_y,a_z,a_x,a_y,a_z\n",
        GOOD + COLS,
        GOOD + COLS + "0,1,2\n",
        GOOD + COLS + ",1,2,3\n",
        GOOD + COLS + "0,1,2,3\n1,1,abc,3\n",
        GOOD + COLS + "0,1,inf,3\n",
        GOOD + COLS + "0.5,1,2,3\n0.25,1,2,3\n",
        GOOD + COLS + "0,1,2,3\n\n1,1,2,3\n",
        GOOD + COLS + "0,1,2,3\n# note: x\n",
    ],
)
def test_malformed_recordings_fail_as_in_python(
    example: Path, db: MotionDatabase, tmp_path: Path, text: str
) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text(text, encoding="utf-8", newline="\n")
    with pytest.raises(MocapFormatError) as err:
        read_recording(csv)
    done = run(example, db.path, csv, "--k", "4")
    assert done.returncode == 1
    assert done.stderr.strip() == f"reconstruct_stream: error: {err.value}"


# The variants' times are 0.1 s apart under a 30 fps header: the Python reader
# warns of that (RecordingRateWarning) and uses 10 Hz, as the C++ reader must.
@pytest.mark.filterwarnings("ignore::sparsemocap.recording.RecordingRateWarning")
def test_well_formed_variants_are_read(example: Path, db: MotionDatabase, tmp_path: Path) -> None:
    """CRLF line ends, spaces, signs, exponents, empty/nan fields, trailing blank lines."""
    text = GOOD + "# noise: none\n" + COLS + "0, +1.5 ,9.81e0,.5\n0.1,NaN,,\n0.2,-1,9.8,2E-1\n\n\n"
    csv = tmp_path / "variants.csv"
    csv.write_bytes(text.replace("\n", "\r\n").encode())
    read_recording(csv)  # the Python reader accepts it too
    done = run(example, db.path, csv, "--k", "4")
    assert done.returncode == 0, done.stderr
    rows, stats = parse(done.stdout)
    assert len(rows) == 3 and stats["frames"] == 3
    assert "held samples: 1" in done.stdout
    assert not math.isnan(rows[1].cost)
