"""The experiments module: settings, perturbations, database subsets, fold
tables and the experiment runner on tiny synthetic folds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer
from PIL import Image
from scipy.spatial.transform import Rotation

from sparsemocap.database import build_database
from sparsemocap.errors import SparsemocapError
from sparsemocap.evaluation import experiments as ex
from sparsemocap.evaluation.report import write_experiments
from sparsemocap.mocap_files import discover, load_motion
from sparsemocap.reconstruction import SENSOR_COUNT_SETTINGS, default_settings
from sparsemocap.sensors.noise import PRESETS
from sparsemocap.sites import SensorSite, default_sites
from sparsemocap.virtual_sensors import simulate


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("experiments") / "data"
    for performer, scale in (("aa", 1.0), ("bb", 1.1), ("cc", 0.92)):
        write_performer(root, performer, "wave", takes=2, n_frames=130, scale=scale)
        write_performer(root, performer, "stomp", takes=1, n_frames=120, scale=scale)
    return root


# --------------------------------------------------------------------------- settings


def test_settings_follow_the_reconstructor() -> None:
    defaults = default_settings()
    s = ex.reconstructor_settings()
    for key in ("k", "window", "min_path", "max_step", "blend", "mode", "smoothing"):
        assert s[key] == defaults[key]
    # the output filter's settings follow each Reconstructor's number of sensors
    assert all(s[key] is None for key in SENSOR_COUNT_SETTINGS)
    assert ex.reconstructor_settings(smoothing_alpha=0.7)["smoothing_alpha"] == 0.7
    assert s["n_paths"] >= s["blend"]
    s = ex.reconstructor_settings(k=17, window=None, smoothing="zero-phase", blend=20)
    assert s["k"] == 17 and s["window"] == defaults["window"] and s["smoothing"] == "zero-phase"
    assert s["n_paths"] == max(20, defaults["n_paths"])
    with pytest.raises(SparsemocapError, match="unknown reconstruction setting"):
        ex.reconstructor_settings(kk=3)
    with pytest.raises(SparsemocapError, match="mode"):
        ex.reconstructor_settings(mode="nonsense")


def test_perturbation_models() -> None:
    assert ex.perturbation_model(None) is None and ex.perturbation_model("ideal") is None
    assert ex.perturbation_model("mpu6050") == PRESETS["mpu6050"]
    mount = ex.perturbation_model("mount-15deg")
    assert mount.misalignment_deg == 15.0 and mount.noise_density_ug == 0 and mount.range_g is None
    both = ex.perturbation_model("xsens-mti", misalignment_deg=5)
    assert both.misalignment_deg == 5 and both.noise_density_ug == PRESETS["xsens-mti"].noise_density_ug
    assert ex.perturbation_model(None, misalignment_deg=3).misalignment_deg == 3
    with pytest.raises(SparsemocapError):
        ex.perturbation_model("no-such-preset")
    assert set(ex.PERTURBATIONS) == {"ideal", "mpu6050", "xsens-mti", "mount-15deg"}


def test_take_seeds_are_reproducible_and_distinct() -> None:
    assert ex._take_seed(0, "mpu6050", "a") == ex._take_seed(0, "mpu6050", "a")
    assert len({ex._take_seed(0, "mpu6050", n) for n in "abcdef"}) == 6
    assert ex._take_seed(0, "mpu6050", "a") != ex._take_seed(1, "mpu6050", "a")


def test_mounting_error_is_a_rotated_mount(folder: Path) -> None:
    """``mount-15deg`` equals simulating sensors whose mount is turned by 15°."""
    motion = load_motion(next(folder.rglob("HDM_aa_wave_001_120.amc")))
    sites = default_sites(motion.skeleton, ["lwrist", "rankle"])
    signals = simulate(motion, sites, fps_out=30.0)
    model = ex.perturbation_model("mount-15deg")
    off = ex.perturb_signals(signals, model, 7, "take")
    assert not np.allclose(off.values, signals.values)
    for s, site in enumerate(sites):
        q, _ = Rotation.align_vectors(off.values[:, s], signals.values[:, s])  # off ≈ q · true
        misalign = q.inv()
        assert np.degrees(misalign.magnitude()) == pytest.approx(15.0, abs=1e-6)
        turned = SensorSite(
            site.name, site.joint, site.offset, (Rotation.from_quat(site.mount) * misalign).as_quat()
        )
        again = simulate(motion, [turned], fps_out=30.0)
        np.testing.assert_allclose(again.values[:, 0], off.values[:, s], atol=1e-9)
    assert ex.perturb_signals(signals, None, 7, "take") is signals


# --------------------------------------------------------------------------- databases


def test_subset_database_equals_a_built_database(folder: Path, tmp_path: Path) -> None:
    full = build_database([folder], tmp_path / "all")
    keep = [i for i, c in enumerate(full.clips) if c.performer == "bb"]
    sub = ex.subset_database(full, keep)
    built = build_database([f.path for f in discover([folder]) if f.performer == "bb"], tmp_path / "bb")
    assert sub.n_frames == built.n_frames
    assert [(c.name, c.start, c.length) for c in sub.clips] == [
        (c.name, c.start, c.length) for c in built.clips
    ]
    for name in built.manifest["arrays"]:
        np.testing.assert_array_equal(sub.array(name), built.array(name), err_msg=name)
    assert sub.manifest["subset_of"] == str(full.path)
    # the reconstructor accepts it
    takes = ex.prepare_takes([next(folder.rglob("HDM_aa_wave_001_120.amc"))], sub)
    r = ex.reconstruct_take(sub, takes[0], ["lwrist", "rwrist"], ex.reconstructor_settings(k=8), True)
    assert np.isfinite(r.metrics.rms_cm) and r.stats["frames"] == takes[0].n_frames


def test_without_take(folder: Path, tmp_path: Path) -> None:
    full = build_database([folder], tmp_path / "all")
    take = ex.prepare_takes([next(folder.rglob("HDM_cc_stomp_001_120.amc"))], full)[0]
    sub, mask = ex.without_take(full, take)
    assert take.name not in {c.name for c in sub.clips}
    assert len(sub.clips) == len(full.clips) - 1
    assert mask.sum() == sub.n_frames and mask.shape == (full.n_frames,)
    other = build_database([f.path for f in discover([folder]) if f.performer != "cc"], tmp_path / "nocc")
    same, none = ex.without_take(other, take)
    assert same is other and none is None


# --------------------------------------------------------------------------- the runner


@pytest.fixture(scope="module")
def experiments(
    folder: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[ex.ExperimentRunner, dict, Path]:
    cache = tmp_path_factory.mktemp("cache")
    runner = ex.ExperimentRunner([folder], cache=cache, settings={"k": 16}, jobs=1)
    doc = ex.run_experiments(runner, list(ex.EXPERIMENTS))
    out = tmp_path_factory.mktemp("out")
    write_experiments(doc, out, command="sparsemocap evaluate --experiment all ...")
    return runner, doc, out


def _pooled_from_folds(block: dict) -> float:
    folds = block["folds"].values()
    return sum(f["mean_rms_cm"] * f["frames"] for f in folds) / sum(f["frames"] for f in folds)


def test_runner_folds_and_databases(experiments: tuple) -> None:
    runner, doc, _ = experiments
    assert [f.name for f in runner.folds] == ["aa", "bb", "cc"]
    assert set(doc["folds"]) == {"aa", "bb", "cc"}
    for name, fold in doc["folds"].items():
        assert name not in fold["database_performers"] and len(fold["database_performers"]) == 2
        assert fold["test_takes"] == 3 and fold["test_frames"] > 0
    # cached: a second runner reuses the databases
    again = ex.ExperimentRunner(runner.data, cache=runner.cache, settings={"k": 16})
    assert again.database_path("aa") == runner.database_path("aa")
    assert again.timings["database_seconds"] == 0.0


def test_sensor_sweep(experiments: tuple) -> None:
    _, doc, _ = experiments
    rows = doc["experiments"]["sensors"]["rows"]
    assert list(rows) == ["1", "2", "3", "4", "5", "6"]
    oracle = {rows[n]["oracle_floor"]["mean_rms_cm"] for n in rows}
    assert len(oracle) == 1  # the oracle does not depend on the sensors
    for n, row in rows.items():
        assert row["sensors"] == list(ex.SENSOR_SETS[int(n)])
        for m in (*ex.METHODS, *ex.BASELINE_METHODS):
            b = row[m]
            assert np.isfinite(b["mean_rms_cm"]) and set(b["folds"]) == {"aa", "bb", "cc"}
            assert b["mean_rms_cm"] == pytest.approx(_pooled_from_folds(b))
            assert b["across_folds"]["mean"] == pytest.approx(
                np.mean([f["mean_rms_cm"] for f in b["folds"].values()])
            )
            assert b["across_folds"]["sd"] == pytest.approx(
                np.std([f["mean_rms_cm"] for f in b["folds"].values()], ddof=1)
            )
        assert row["oracle_floor"]["mean_rms_cm"] <= row["nearest_neighbour"]["mean_rms_cm"] + 1e-9
        assert row["reconstruction"]["frames"] == row[ex.METHODS[0]]["frames"]


def test_classes_stats_and_per_frame(experiments: tuple) -> None:
    _, doc, _ = experiments
    e = doc["experiments"]
    classes = e["classes"]
    for m in ex.METHODS:
        groups = classes[m]["groups"]
        assert set(groups) == {"wave", "stomp"}
        frames = sum(g["frames"] for g in groups.values())
        assert frames == classes[m]["frames"]
        weighted = sum(g["frames"] * g["mean_rms_cm"] for g in groups.values()) / frames
        assert weighted == pytest.approx(classes[m]["mean_rms_cm"])
    # the classes experiment reuses the 4-sensor run of the sweep
    assert classes[ex.METHODS[0]]["mean_rms_cm"] == e["sensors"]["rows"]["4"][ex.METHODS[0]]["mean_rms_cm"]
    stats = e["stats"]
    assert sum(c["frames"] for c in stats["per_class"].values()) == stats["total"]["frames"]
    assert (
        sum(c["reconstructed_frames"] for c in stats["per_class"].values())
        == stats["total"]["reconstructed_frames"]
    )
    for c in stats["per_class"].values():
        assert 0 <= c["reconstructed_frames"] <= c["frames"]
        assert c["ratio"] == pytest.approx(c["reconstructed_frames"] / c["frames"])
    pf = e["per-frame"]
    assert pf["frames"] == max(f["test_frames"] for f in doc["folds"].values()) or pf["frames"] > 0
    for s in pf["series"].values():
        assert len(s["per_frame_rms_cm"]) == pf["frames"]
        assert np.mean(s["per_frame_rms_cm"]) == pytest.approx(s["mean_rms_cm"], abs=1e-3)


def test_robustness(experiments: tuple) -> None:
    _, doc, _ = experiments
    e = doc["experiments"]["robustness"]
    assert list(e["rows"]) == list(ex.PERTURBATIONS)
    ideal = e["rows"]["ideal"][ex.METHODS[0]]["mean_rms_cm"]
    assert ideal == doc["experiments"]["sensors"]["rows"]["4"][ex.METHODS[0]]["mean_rms_cm"]
    assert e["rows"]["mount-15deg"]["model"]["misalignment_deg"] == 15.0
    nn = {p: e["rows"][p]["nearest_neighbour"]["mean_rms_cm"] for p in ex.PERTURBATIONS}
    assert nn["mpu6050"] != nn["ideal"] and nn["mount-15deg"] != nn["ideal"]


def test_experiment_report_files(experiments: tuple) -> None:
    _, doc, out = experiments
    text = (out / "report.md").read_text(encoding="utf-8")
    stored = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert stored["schema"] == "sparsemocap-experiments/1"
    assert stored["plots"] == ["fig3_sensors.png", "fig4_classes.png", "fig5_per_frame.png", "robustness.png"]
    for name in stored["plots"]:
        assert f"]({name})" in text
        with Image.open(out / name) as img:
            img.verify()
        with Image.open(out / name) as img:
            assert img.format == "PNG" and img.size[0] > 500
    for heading in (
        "Error versus number of sensors",
        "Error per motion class",
        "Reconstruction statistics per class",
        "Per-frame error",
        "Robustness",
        "Run time",
    ):
        assert heading in text


def test_parallel_runs_equal_serial_runs(folder: Path, experiments: tuple) -> None:
    runner, _, _ = experiments
    par = ex.ExperimentRunner([folder], cache=runner.cache, settings={"k": 16}, jobs=2)
    key = (ex.SENSOR_SETS[2], "mpu6050")
    par.ensure([key])
    runner.ensure([key])
    a = {(r.method, r.name): r.metrics.rms_cm for r in par._memo[key]}
    b = {(r.method, r.name): r.metrics.rms_cm for r in runner._memo[key]}
    assert a == b and len(a) == 9 * 3


def test_leave_one_take_out_runner(folder: Path, tmp_path: Path) -> None:
    runner = ex.ExperimentRunner([folder], protocol="loto", cache=tmp_path, settings={"k": 16})
    res = runner.results(ex.SENSOR_SETS[4])
    assert {runner.database_path(f.name) for f in runner.folds} == {runner.database_path("aa")}
    assert len(res[ex.METHODS[0]]) == 9 and len(res["oracle_floor"]) == 9
    # every take was searched without its own clip, its performer's other takes allowed
    assert all(np.isfinite(r.metrics.rms_cm) for rs in res.values() for r in rs)
    with pytest.raises(SparsemocapError, match="protocol"):
        ex.ExperimentRunner([folder], protocol="nope", cache=tmp_path)


def test_a_reused_reconstructor_forgets_the_previous_take(folder: Path, tmp_path: Path) -> None:
    db = build_database([f.path for f in discover([folder]) if f.performer != "cc"], tmp_path / "db")
    takes = ex.prepare_takes(
        [next(folder.rglob("HDM_cc_wave_001_120.amc")), next(folder.rglob("HDM_cc_stomp_001_120.amc"))], db
    )
    settings = ex.reconstructor_settings(k=16)
    sensors = ["lwrist", "rwrist", "lankle", "rankle"]
    rec = ex.make_reconstructor(db, sensors, settings, True)
    ex.reconstruct_take(db, takes[0], sensors, settings, True, reconstructor=rec)
    reused = ex.reconstruct_take(db, takes[1], sensors, settings, True, reconstructor=rec)
    fresh = ex.reconstruct_take(db, takes[1], sensors, settings, True)
    np.testing.assert_array_equal(reused.metrics.per_frame_rms_cm, fresh.metrics.per_frame_rms_cm)
    for key in ex.STAT_KEYS:
        assert reused.stats[key] == fresh.stats[key], key


# --------------------------------------------------------------------------- orientation, real data


@pytest.fixture(scope="module")
def hdm05_small(hdm05_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two takes per performer (bd, bk, dg) of two HDM05 classes: three small folds."""
    root = tmp_path_factory.mktemp("hdm05-small")
    (root / "asf").symlink_to(hdm05_dir / "asf")
    for motion_class, numbers in (
        ("squat1Reps", ("001", "013", "025")),
        ("kickLFront1Reps", ("001", "007", "013")),
    ):
        (root / "amc" / motion_class).mkdir(parents=True)
        for n in numbers:
            [src] = (hdm05_dir / "amc" / motion_class).glob(f"HDM_*_{motion_class}_{n}_120.amc")
            (root / "amc" / motion_class / src.name).symlink_to(src)
    return root


@pytest.mark.slow
def test_experiments_with_orientation_on_hdm05(hdm05_small: Path, tmp_path: Path) -> None:
    """``evaluate --experiment … --orientation``: the test takes get simulated
    orientations and the search uses them — other numbers than without, every
    fold reconstructed, and the report records the setting."""
    from sparsemocap.cli import main

    docs = {}
    for label, extra in (("with", ["--orientation"]), ("without", [])):
        out = tmp_path / label
        args = ["evaluate", "--experiment", "stats,classes,robustness", "--data", str(hdm05_small), "--cache",
                str(tmp_path / "cache"), "--jobs", "1", "-k", "32", "--out", str(out), "-q", *extra]  # fmt: skip
        assert main(args) == 0
        docs[label] = json.loads((out / "results.json").read_text(encoding="utf-8"))
    assert docs["with"]["settings"]["orientation"] is True
    assert docs["without"]["settings"]["orientation"] is False
    assert "--orientation" in (tmp_path / "with" / "report.md").read_text(encoding="utf-8")
    with_rows = docs["with"]["experiments"]["classes"]
    without_rows = docs["without"]["experiments"]["classes"]
    for method in ex.METHODS:
        a, b = with_rows[method]["mean_rms_cm"], without_rows[method]["mean_rms_cm"]
        assert np.isfinite(a) and a != b
    # the baselines ignore orientations: the same numbers
    assert with_rows["mean_pose"] == without_rows["mean_pose"]
    assert docs["with"]["experiments"]["stats"]["total"]["frames"] > 0
    # robustness: with orientations also the fused IMU's orientation errors
    rows = docs["with"]["experiments"]["robustness"]["rows"]
    assert list(rows) == [*ex.PERTURBATIONS, "bno085"]
    assert list(docs["without"]["experiments"]["robustness"]["rows"]) == list(ex.PERTURBATIONS)
    assert rows["bno085"][ex.METHODS[0]]["mean_rms_cm"] != rows["ideal"][ex.METHODS[0]]["mean_rms_cm"]
    assert "orientation errors (bno085)" in (tmp_path / "with" / "report.md").read_text(encoding="utf-8")
