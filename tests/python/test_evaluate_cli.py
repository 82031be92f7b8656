"""``sparsemocap evaluate`` end to end: metrics.json schema and consistency,
report.md and plots, the held-out refusal, protocols, noise; and a slow run
on real HDM05 data."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_amc, write_asf, write_performer
from PIL import Image

from sparsemocap.cli import main
from sparsemocap.database import build_database
from sparsemocap.reconstruction import MODES

SENSORS = "lwrist,rwrist,lankle,rankle"
PLOTS = ("per_frame.png", "per_class.png", "per_joint.png")


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Database performers aa, bb (two classes); test performer cc; an extra
    take of aa that is not in the database."""
    root = tmp_path_factory.mktemp("evaluate")
    db_src = root / "db_src"
    for performer, scale in (("aa", 1.0), ("bb", 1.1)):
        write_performer(db_src, performer, "wave", takes=2, n_frames=200, scale=scale)
        write_performer(db_src, performer, "stomp", takes=1, n_frames=180, scale=scale)
    tests = root / "tests"
    write_performer(tests, "cc", "wave", takes=2, n_frames=160, scale=0.95)
    write_performer(tests, "cc", "stomp", takes=1, n_frames=150, scale=0.95)
    overlap = root / "overlap"
    (overlap / "asf").mkdir(parents=True)
    write_asf(overlap / "asf" / "HDM_aa.asf")
    (overlap / "amc" / "jump").mkdir(parents=True)
    write_amc(overlap / "amc" / "jump" / "HDM_aa_jump_001_120.amc", n_frames=150, freq=1.3)
    db = build_database([db_src], root / "db")
    return {"root": root, "db": str(db.path), "db_src": db_src, "tests": tests, "overlap": overlap}


def _evaluate(data: dict, out: Path, *extra: str, inputs: list[str] | None = None) -> int:
    args = [
        "evaluate",
        "--db",
        data["db"],
        "--sensors",
        SENSORS,
        "--out",
        str(out),
        "-k",
        "32",
        "--quiet",
        *extra,
        *(inputs if inputs is not None else [str(data["tests"])]),
    ]
    return main(args)


@pytest.fixture(scope="module")
def report(data: dict) -> tuple[Path, dict]:
    out = data["root"] / "report"
    assert _evaluate(data, out) == 0
    return out, json.loads((out / "metrics.json").read_text(encoding="utf-8"))


def _finite(x: object) -> bool:
    return isinstance(x, float) and math.isfinite(x)


def test_metrics_fields_and_types(report: tuple[Path, dict]) -> None:
    _, m = report
    assert _finite(m["mean_rms_cm"]) and m["mean_rms_cm"] > 0
    assert _finite(m["mean_rms_reduced_cm"])
    for key in (
        "angle_error_deg",
        "global_angle_error_deg",
        "jitter_m_s3",
        "jitter_truth_m_s3",
        "seconds_per_frame",
        "wall_seconds",
    ):
        assert _finite(m[key]) and m[key] >= 0, key
    assert m["seconds_per_frame"] > 0
    assert isinstance(m["frames"], int) and isinstance(m["takes"], int)
    assert m["takes"] == 3
    assert m["sensors"] == SENSORS.split(",")
    assert m["mode"] in MODES
    assert m["accel_reconstruction"] is True and m["method"] == "with_reconstruction"
    assert set(m["per_class"]) == {"wave", "stomp"}
    assert all(_finite(v) for v in m["per_class"].values())
    assert len(m["per_take"]) == 3
    for t in m["per_take"]:
        assert {"name", "class", "frames", "mean_rms_cm"} <= set(t)
        assert isinstance(t["name"], str) and isinstance(t["frames"], int) and _finite(t["mean_rms_cm"])
        assert t["performer"] == "cc"
    rec = m["reconstruction"]
    assert isinstance(rec["reconstructed_frames"], int) and isinstance(rec["reconstructed_paths"], int)
    assert 0.0 <= rec["ratio"] <= 1.0
    assert rec["ratio"] == pytest.approx(rec["reconstructed_frames"] / m["frames"])
    assert set(m["baselines"]) == {"oracle_floor", "nearest_neighbour", "mean_pose", "olng_no_reconstruction"}
    assert all(_finite(v) for v in m["baselines"].values())
    assert m["protocol"]["name"] == "lopo" and m["protocol"]["allow_overlap"] is False
    assert m["protocol"]["database_performers"] == ["aa", "bb"]
    assert m["protocol"]["test_performers"] == ["cc"]
    assert len(m["per_joint_cm"]) == 30
    assert m["noise"] is None
    assert m["command"].startswith("sparsemocap evaluate --db ") and "-k 32" in m["command"]
    assert set(m["methods"]) == {
        "with_reconstruction",
        "without_reconstruction",
        "nearest_neighbour",
        "mean_pose",
        "oracle_floor",
    }
    assert m["comparison"]["with_reconstruction"] == pytest.approx(m["mean_rms_cm"])
    assert m["comparison"]["without_reconstruction"] == pytest.approx(
        m["baselines"]["olng_no_reconstruction"]
    )


def test_metrics_are_consistent(report: tuple[Path, dict]) -> None:
    _, m = report
    frames = m["frames"]
    assert sum(t["frames"] for t in m["per_take"]) == frames
    assert sum(m["per_class_frames"].values()) == frames
    by_take = sum(t["frames"] * t["mean_rms_cm"] for t in m["per_take"]) / frames
    by_class = sum(m["per_class_frames"][c] * v for c, v in m["per_class"].items()) / frames
    assert by_take == pytest.approx(m["mean_rms_cm"], rel=1e-12)
    assert by_class == pytest.approx(m["mean_rms_cm"], rel=1e-12)
    assert (
        sum(t["reconstructed_frames"] for t in m["per_take"]) == m["reconstruction"]["reconstructed_frames"]
    )
    # the oracle floor picks the best single database pose per frame: never above the
    # nearest neighbour, which outputs a database pose too
    assert m["baselines"]["oracle_floor"] <= m["baselines"]["nearest_neighbour"] + 1e-9
    assert m["methods"]["with_reconstruction"]["mean_rms_cm"] == pytest.approx(m["mean_rms_cm"])
    assert m["mean_rms_cm"] >= 0 and m["mean_rms_reduced_cm"] >= 0


def test_report_and_plots(report: tuple[Path, dict]) -> None:
    out, m = report
    text = (out / "report.md").read_text(encoding="utf-8")
    for name in PLOTS:
        assert f"]({name})" in text
        with Image.open(out / name) as img:
            img.verify()
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.size[0] > 400 and img.size[1] > 300
            assert len(set(np.asarray(img.convert("L")).ravel().tolist())) > 10  # not blank
    assert m["plots"] == list(PLOTS)
    assert "oracle floor" in text and "Reconstruction statistics" in text
    assert f"{m['mean_rms_cm']:.2f}" in text


def test_refuses_a_performer_in_the_database(
    data: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "refused"
    assert _evaluate(data, out, inputs=[str(data["overlap"])]) == 1
    err = capsys.readouterr().err
    assert "performer 'aa'" in err and "allow_overlap" in err
    assert not (out / "metrics.json").exists()
    assert _evaluate(data, out, "--allow-overlap", inputs=[str(data["overlap"])]) == 0
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["protocol"]["allow_overlap"] is True and m["protocol"]["test_performers"] == ["aa"]


def test_refuses_a_test_take_in_the_database(
    data: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    take = next(Path(data["db_src"]).rglob("HDM_aa_wave_001_120.amc"))
    assert _evaluate(data, tmp_path / "x", "--allow-overlap", inputs=[str(take)]) == 1
    assert "itself in the database" in capsys.readouterr().err


def test_leave_one_take_out_excludes_the_take(data: dict, tmp_path: Path) -> None:
    take = next(Path(data["db_src"]).rglob("HDM_aa_wave_001_120.amc"))
    out = tmp_path / "loto"
    assert _evaluate(data, out, "--protocol", "loto", inputs=[str(take)]) == 0
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["protocol"]["name"] == "loto" and m["protocol"]["allow_overlap"] is True
    assert m["takes"] == 1 and m["per_take"][0]["name"] == take.stem


def test_without_reconstruction_and_noise(data: dict, tmp_path: Path) -> None:
    out = tmp_path / "ur"
    assert (
        _evaluate(data, out, "--no-accel-reconstruction", "--no-compare", "--noise", "mpu6050", "--seed", "3")
        == 0
    )
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert m["accel_reconstruction"] is False and m["method"] == "without_reconstruction"
    assert m["reconstruction"]["reconstructed_frames"] == 0
    assert m["comparison"] is None and "with_reconstruction" not in m["methods"]
    assert m["baselines"]["olng_no_reconstruction"] == pytest.approx(m["mean_rms_cm"])
    assert m["noise"] == {"model": "mpu6050", "seed": 3, "misalignment_deg": 0.0}
    # reproducible: the same seed gives the same numbers
    out2 = tmp_path / "ur2"
    assert (
        _evaluate(
            data, out2, "--no-accel-reconstruction", "--no-compare", "--noise", "mpu6050", "--seed", "3"
        )
        == 0
    )
    m2 = json.loads((out2 / "metrics.json").read_text(encoding="utf-8"))
    assert m2["mean_rms_cm"] == m["mean_rms_cm"]
    assert m2["baselines"]["nearest_neighbour"] == m["baselines"]["nearest_neighbour"]


def test_usage_errors(data: dict, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["evaluate", "--out", str(tmp_path / "a"), str(data["tests"])]) == 1
    assert "--db" in capsys.readouterr().err
    assert main(["evaluate", "--db", data["db"], "--out", str(tmp_path / "b")]) == 1
    assert "TEST_INPUT" in capsys.readouterr().err
    assert (
        main(
            [
                "evaluate",
                "--experiment",
                "nonsense",
                "--data",
                str(data["tests"]),
                "--out",
                str(tmp_path / "c"),
            ]
        )
        == 1
    )
    assert "unknown experiment" in capsys.readouterr().err
    assert _evaluate(data, tmp_path / "d", "--plot-take", "absent") == 1
    assert "absent" in capsys.readouterr().err


@pytest.mark.slow
def test_evaluate_on_hdm05(hdm05_dir: Path, tmp_path: Path) -> None:
    """One performer-out fold on real data (database of bk and dg, four takes
    of bd): the reconstruction clearly beats the mean pose, and the oracle
    floor is the lowest number."""
    db = build_database([hdm05_dir], tmp_path / "db", exclude_performers=["bd"], jobs=2)
    takes = [
        next((hdm05_dir / "amc" / c).glob(f"HDM_bd_{c}_00*_120.amc"))
        for c in ("jogLeftCircle4StepsRstart", "squat1Reps", "throwBasketball", "grabHighR")
    ]
    out = tmp_path / "report"
    assert (
        main(
            [
                "evaluate",
                "--db",
                str(db.path),
                "--sensors",
                SENSORS,
                "--out",
                str(out),
                "--quiet",
                *map(str, takes),
            ]
        )
        == 0
    )
    m = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    b = m["baselines"]
    assert m["takes"] == 4 and m["frames"] > 150
    assert m["mean_rms_cm"] < b["mean_pose"] - 5.0
    assert m["mean_rms_cm"] < b["nearest_neighbour"]
    others = [m["mean_rms_cm"], b["olng_no_reconstruction"], b["nearest_neighbour"], b["mean_pose"]]
    assert b["oracle_floor"] < min(others)
    assert 3.0 < b["oracle_floor"] < 20.0
    for name in PLOTS:
        with Image.open(out / name) as img:
            img.verify()
