"""The paper's experiments and the evaluation of a reconstruction method.

Two entry points share the machinery of this module:

* :func:`evaluate_database` — one database, held-out test takes: every
  method (the reconstruction with and without acceleration reconstruction)
  and baseline (nearest neighbour, mean pose, oracle floor) on every take.
  ``sparsemocap evaluate --db`` writes it as ``metrics.json`` / ``report.md``
  (:mod:`~sparsemocap.evaluation.report`).
* :class:`ExperimentRunner` — a data folder, a protocol and its folds, and the
  paper's experiments on them (:data:`EXPERIMENTS`: error versus number of
  sensors, error per motion class, reconstruction statistics per class,
  per-frame error of one take, robustness to sensor errors).  Fold databases
  are built once into a cache directory and reused; runs are memoised, so
  experiments that need the same run (classes, stats and per-frame all use the
  4-sensor run) compute it once.

Protocols (``docs/evaluation.md`` section 4):

* ``lopo`` — leave one performer out: per performer a database built from
  the other performers' takes (:func:`~sparsemocap.database.build_database`).
* ``loto`` — leave one take out: one database of every take; each test take
  is reconstructed against that database *without its own clip*
  (:func:`subset_database`, an in-memory copy of the other clips' rows —
  identical to a database built without the take, as the tests check),
  since the :class:`~sparsemocap.reconstruction.Reconstructor` takes no row
  mask.  The baselines use :func:`~sparsemocap.evaluation.protocols.database_mask`
  rows of the same database.

Fold results are grouped by test performer in both protocols, so "mean and
spread across folds" is always over the performers.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
import warnings
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from .. import __version__
from ..database import MotionDatabase, build_database
from ..errors import SparsemocapError
from ..mocap_files import MocapFile, discover, load_motion
from ..parallel import Runner, describe
from ..progress import ProgressCallback
from ..reconstruction import MODES, SENSOR_COUNT_SETTINGS, Reconstructor, default_settings
from ..sensors.noise import SensorErrorModel, get_preset
from ..sensors.noise import apply as apply_noise
from ..skeleton import Motion
from ..virtual_sensors import SensorSignals
from .baselines import RetargetedPoses, mean_pose, nearest_neighbour, oracle_floor
from .metrics import Summary, TakeMetrics, evaluate_take, summarize
from .protocols import check_held_out, prepare_test_take, split_leave_one_performer_out

__all__ = [
    "EXPERIMENTS",
    "PROTOCOL_NAMES",
    "METHODS",
    "BASELINE_METHODS",
    "SENSOR_SETS",
    "PERTURBATIONS",
    "ORIENTATION_PERTURBATIONS",
    "STAT_KEYS",
    "reconstructor_settings",
    "perturbation_model",
    "PreparedTake",
    "TakeResult",
    "prepare_takes",
    "perturb_signals",
    "subset_database",
    "without_take",
    "make_reconstructor",
    "reconstruct_take",
    "Evaluation",
    "evaluate_database",
    "fold_table",
    "ExperimentRunner",
    "run_experiments",
]

#: Experiment names of :func:`run_experiments` (``--experiment``).
EXPERIMENTS = ("sensors", "classes", "stats", "per-frame", "robustness")
#: Protocols: leave one performer out (default), leave one take out.
PROTOCOL_NAMES = ("lopo", "loto")
#: The reconstruction method with and without acceleration reconstruction
#: ("R" and "UR" in the paper; without it, it is the OLNG of Tautges 2011).
METHODS = ("with_reconstruction", "without_reconstruction")
#: Baselines; ``oracle_floor`` is an oracle (it uses the truth), not a method.
BASELINE_METHODS = ("nearest_neighbour", "mean_pose", "oracle_floor")

#: The sensor placements of the error-versus-number-of-sensors experiment.
#: The paper (Cui et al. 2017, section 4.1) states only the 6-sensor layout —
#: the four limb ends plus head and chest; 4 = wrists and ankles, 5 = + head
#: and 6 = + chest follow the issue; 1–3 are our choice (one wrist, both
#: wrists, both wrists and one ankle).
SENSOR_SETS: Mapping[int, tuple[str, ...]] = {
    1: ("rwrist",),
    2: ("lwrist", "rwrist"),
    3: ("lwrist", "rwrist", "rankle"),
    4: ("lwrist", "rwrist", "lankle", "rankle"),
    5: ("lwrist", "rwrist", "lankle", "rankle", "head"),
    6: ("lwrist", "rwrist", "lankle", "rankle", "head", "chest"),
}
#: Sensor errors of the robustness experiment, applied to the test takes'
#: simulated signals only (the database stays ideal).  ``mount-15deg`` turns
#: each sensor by 15° about a random (seeded) axis: for an accelerometer that
#: is exactly the noise model's mounting misalignment (the reading is
#: ``R_misᵀ f``), so it is that model with no other error.
PERTURBATIONS = ("ideal", "mpu6050", "xsens-mti", "mount-15deg")
#: Added to the robustness experiment when it runs with orientations: a
#: fused IMU's orientation errors (heading offset and drift, tilt noise).
ORIENTATION_PERTURBATIONS = ("bno085",)
#: Counters of :attr:`Reconstructor.stats` summed over takes.
STAT_KEYS = (
    "frames",
    "reconstructed_frames",
    "reconstructed_paths",
    "reconstructed_path_edges",
    "reconstructed_edges",
    "frames_with_reconstructed_edges",
    "frames_reaching_min_path",
)

#: Keyword arguments of :class:`Reconstructor` an evaluation may set.
_SETTING_KEYS = (
    "k",
    "window",
    "min_path",
    "max_step",
    "n_paths",
    "blend",
    "mode",
    "threshold",
    "smoothing",
    "smoothing_alpha",
    "weights",
    "feature_lowpass",
    "lowpass_weight",
    "blend_weighting",
    "blend_sigma",
    "smoothing_stages",
    "orientation_weight",
    "local_regression",
    "angular_velocity_weight",
    "search_budget",
    "smoothing_spread",
    "orientation",
    "angular_velocity",
)


# --------------------------------------------------------------------------- settings


def reconstructor_settings(**overrides: object) -> dict:
    """The Reconstructor keywords of an evaluation: its own defaults
    (:func:`~sparsemocap.reconstruction.default_settings`, the C++ config's,
    so they follow the method), with ``overrides``
    (``None`` values keep the default).

    ``smoothing`` may also be ``"zero-phase"`` (offline: the live filter is
    off and :meth:`Reconstructor.run` smooths forward and backward).
    ``orientation`` (default False) is not a Reconstructor keyword: True
    simulates the test takes' sensor orientations and searches with them;
    ``angular_velocity`` (default False) the same for their angular
    velocities (a gyroscope).
    ``reconstruct_accelerations`` is not a setting: every evaluation runs
    both variants (:data:`METHODS`).
    The output filter's settings (:data:`~sparsemocap.reconstruction.SENSOR_COUNT_SETTINGS`)
    stay ``None`` unless given: each Reconstructor then takes the default
    for its number of sensors (1-2 sensors smooth more).

    Raises:
        SparsemocapError: an unknown keyword or mode.
    """
    defaults = dict(default_settings(), orientation=False, angular_velocity=False)
    settings = {k: defaults[k] for k in _SETTING_KEYS}
    unknown = sorted(set(overrides) - set(_SETTING_KEYS))
    if unknown:
        raise SparsemocapError(
            f"unknown reconstruction setting(s) {unknown}; known: {', '.join(_SETTING_KEYS)}"
        )
    settings.update(dict.fromkeys(SENSOR_COUNT_SETTINGS))
    settings.update({k: v for k, v in overrides.items() if v is not None})
    if settings["mode"] not in MODES:
        raise SparsemocapError(f"mode {settings['mode']!r} is not one of {list(MODES)}")
    if settings["smoothing"] not in ("causal", "zero-phase", "none"):
        raise SparsemocapError(f"smoothing {settings['smoothing']!r} is not causal, zero-phase or none")
    settings["n_paths"] = max(int(settings["n_paths"]), int(settings["blend"]))
    return settings


def _json_settings(settings: Mapping[str, object]) -> dict:
    """Settings with ``inf`` as the string ``"inf"`` (strict JSON)."""
    return {k: (str(v) if isinstance(v, float) and not math.isfinite(v) else v) for k, v in settings.items()}


def perturbation_model(name: str | None, misalignment_deg: float | None = None) -> SensorErrorModel | None:
    """The sensor error model of a perturbation name: a noise preset
    (``ideal``, ``mpu6050``, ``xsens-mti``, …) or ``mount-<deg>deg``, with
    ``misalignment_deg`` (if given) replacing the preset's mounting error.
    ``None`` when nothing changes the signals."""
    model: SensorErrorModel | None
    if name is None or name == "ideal":
        model = None
    elif name.startswith("mount-") and name.endswith("deg"):
        try:
            deg = float(name[len("mount-") : -len("deg")])
        except ValueError:
            raise SparsemocapError(f"perturbation {name!r}: expected mount-<degrees>deg") from None
        model = SensorErrorModel(name=name, misalignment_deg=deg)
    else:
        model = get_preset(name)
    if misalignment_deg:
        model = replace(
            model or SensorErrorModel(name=f"mount-{misalignment_deg:g}deg"),
            misalignment_deg=float(misalignment_deg),
        )
    if model is not None and model.is_ideal():
        return None
    return model


def _take_seed(seed: int, perturbation: str, take: str) -> int:
    """A per-take seed: the same take and perturbation always draw the same
    errors, different takes draw different ones."""
    salt = zlib.crc32(f"{perturbation}/{take}".encode())
    return int(np.random.SeedSequence([int(seed), salt]).generate_state(1)[0])


# --------------------------------------------------------------------------- takes


@dataclass(eq=False)
class PreparedTake:
    """A held-out take: its ground truth at the database rate and its
    virtual sensor signals (every site of the database unless chosen)."""

    name: str
    performer: str
    motion_class: str
    source: str
    truth: Motion
    signals: SensorSignals

    @property
    def n_frames(self) -> int:
        """Frames of the ground truth."""
        return self.truth.n_frames


@dataclass(eq=False)
class TakeResult:
    """One method on one take.

    Attributes:
        method: a name of :data:`METHODS` or :data:`BASELINE_METHODS`.
        name, performer, motion_class: the take's labels.
        metrics: every metric of the take.
        stats: the Reconstructor's counters and timing (methods only).
        seconds: wall time of the method on the take (reconstruction only,
            not the scoring).
    """

    method: str
    name: str
    performer: str
    motion_class: str
    metrics: TakeMetrics
    stats: dict | None = None
    seconds: float = 0.0

    @property
    def n_frames(self) -> int:
        """Frames that were scored."""
        return self.metrics.n_frames


def prepare_takes(
    files: Iterable[MocapFile | str | os.PathLike],
    db: MotionDatabase,
    sensors: Sequence[str] | None = None,
    progress: ProgressCallback | None = None,
    orientation: bool = False,
    angular_velocity: bool = False,
) -> list[PreparedTake]:
    """:func:`~sparsemocap.evaluation.protocols.prepare_test_take` of every
    file, keeping its labels (``orientation``, ``angular_velocity``: with the
    sensors' simulated orientations, angular velocities)."""
    files = list(files)
    out = []
    for i, f in enumerate(files, 1):
        entry = f if isinstance(f, MocapFile) else None
        motion = load_motion(f)
        truth, signals = prepare_test_take(
            motion, db, sensors, orientation=orientation, angular_velocity=angular_velocity
        )
        path = entry.path if entry else Path(f)
        out.append(
            PreparedTake(
                path.stem, motion.performer, motion.motion_class, str(Path(path).resolve()), truth, signals
            )
        )
        if progress:
            progress(i, len(files), path.name)
    return out


def perturb_signals(
    signals: SensorSignals, model: SensorErrorModel | None, seed: int, take_name: str
) -> SensorSignals:
    """``signals`` with the sensor error ``model`` applied (per-take seed
    from ``seed``, the model's name and the take's name); unchanged when
    ``model`` is None."""
    if model is None:
        return signals
    return apply_noise(signals, model, seed=_take_seed(seed, model.name, take_name))


# --------------------------------------------------------------------------- databases


def subset_database(db: MotionDatabase, keep_clips: Sequence[int]) -> MotionDatabase:
    """An in-memory database of some clips of ``db`` (their rows copied,
    clip table and ``clip_index`` renumbered): what
    :func:`~sparsemocap.database.build_database` of just those clips' files
    would give, without reading any mocap.  Its ``manifest["subset_of"]``
    names ``db``."""
    keep = sorted({int(c) for c in keep_clips})
    if not keep:
        raise SparsemocapError(f"{db.path}: a database subset needs at least one clip")
    rows = np.concatenate(
        [np.arange(db.clips[c].start, db.clips[c].start + db.clips[c].length) for c in keep]
    )
    arrays = {name: np.ascontiguousarray(np.asarray(db.array(name))[rows]) for name in db.manifest["arrays"]}
    remap = np.full(len(db.clips), -1, dtype=np.int32)
    remap[keep] = np.arange(len(keep), dtype=np.int32)
    arrays["clip_index"] = remap[np.asarray(db.clip_index)[rows]]
    for a in arrays.values():
        a.setflags(write=False)
    clips, start = [], 0
    for c in keep:
        info = asdict(db.clips[c])
        info["start"] = start
        start += info["length"]
        clips.append(info)
    manifest = dict(db.manifest, clips=clips, n_frames=int(rows.size), subset_of=str(db.path))
    return MotionDatabase(db.path, manifest, arrays)


def _take_clips(db: MotionDatabase, take: PreparedTake) -> list[int]:
    """Clips of ``db`` that are the take itself (same resolved source or name)."""
    return [
        i
        for i, c in enumerate(db.clips)
        if (c.source and str(Path(c.source).resolve()) == take.source) or c.name == take.name
    ]


def without_take(db: MotionDatabase, take: PreparedTake) -> tuple[MotionDatabase, np.ndarray | None]:
    """Leave-one-take-out: ``db`` without the take's own clip, as a database
    for the Reconstructor and as a row mask for the baselines (``None`` and
    ``db`` itself when the take is not in it)."""
    own = set(_take_clips(db, take))
    if not own:
        return db, None
    mask = ~np.isin(np.asarray(db.clip_index), sorted(own))
    return subset_database(db, [i for i in range(len(db.clips)) if i not in own]), mask


# --------------------------------------------------------------------------- one take


def _simulated_inputs(settings: Mapping[str, object]) -> dict[str, bool]:
    """The optional sensor inputs an evaluation simulates for its test takes."""
    return {
        "orientation": bool(dict(settings).get("orientation", False)),
        "angular_velocity": bool(dict(settings).get("angular_velocity", False)),
    }


def make_reconstructor(
    db: MotionDatabase, sensors: Sequence[str], settings: Mapping[str, object], reconstruct: bool
) -> Reconstructor:
    """The :class:`Reconstructor` of an evaluation setting (``smoothing``
    ``"zero-phase"`` turns the live filter off; :func:`reconstruct_take`
    smooths offline)."""
    settings = dict(settings)
    smoothing = settings.pop("smoothing")
    settings.pop("orientation", None)
    settings.pop("angular_velocity", None)
    live = "none" if smoothing == "zero-phase" else smoothing
    return Reconstructor(db, list(sensors), reconstruct_accelerations=reconstruct, smoothing=live, **settings)


def reconstruct_take(
    db: MotionDatabase,
    take: PreparedTake,
    sensors: Sequence[str],
    settings: Mapping[str, object],
    reconstruct: bool,
    signals: SensorSignals | None = None,
    reconstructor: Reconstructor | None = None,
) -> TakeResult:
    """Reconstruct ``take`` from its (possibly perturbed) ``signals`` and score it.

    ``reconstructor`` (from :func:`make_reconstructor` with the same
    arguments) is reused after :meth:`~Reconstructor.reset`, which forgets
    the previous take entirely; otherwise one is made."""
    smoothing = settings["smoothing"]
    if reconstructor is None:
        rec = make_reconstructor(db, sensors, settings, reconstruct)
    else:
        rec = reconstructor
        rec.reset()
    signals = (take.signals if signals is None else signals).select(list(sensors))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # resampling / sensor-dropped notes: the signals are ours
        result = rec.run(
            signals,
            smoothing=smoothing,
            orientation=bool(settings.get("orientation", False)),
            angular_velocity=bool(settings.get("angular_velocity", False)),
        )
    seconds = time.perf_counter() - t0
    metrics = evaluate_take(take.truth, result.motion.rotations, name=take.name)
    return TakeResult(
        METHODS[0] if reconstruct else METHODS[1],
        take.name,
        take.performer,
        take.motion_class,
        metrics,
        dict(result.stats),
        seconds,
    )


class _Baselines:
    """The baselines of one database, with what they can share across takes
    (retargeted poses per test skeleton, the mean pose per mask)."""

    def __init__(self, db: MotionDatabase) -> None:
        self.db = db
        self._poses: dict = {}
        self._mean: dict = {}

    def run(
        self,
        which: Sequence[str],
        take: PreparedTake,
        sensors: Sequence[str],
        signals: SensorSignals,
        mask: np.ndarray | None,
        allow_overlap: bool,
    ) -> list[TakeResult]:
        out = []
        for name in which:
            t0 = time.perf_counter()
            if name == "oracle_floor":
                sk = take.truth.skeleton
                key = (sk.names, sk.offsets.tobytes())
                if key not in self._poses:
                    self._poses[key] = RetargetedPoses(self.db, sk, "all")
                rot = oracle_floor(
                    self.db, take.truth, mask=mask, poses=self._poses[key], allow_overlap=allow_overlap
                )
            elif name == "nearest_neighbour":
                rot = nearest_neighbour(self.db, signals, list(sensors), mask=mask)
            elif name == "mean_pose":
                key = None if mask is None else hashlib.sha1(np.packbits(mask).tobytes()).hexdigest()
                if key not in self._mean:
                    self._mean[key] = mean_pose(self.db, 1, mask=mask)[0]
                rot = np.repeat(self._mean[key][None], take.n_frames, axis=0)
            else:
                raise SparsemocapError(f"unknown baseline {name!r}; known: {', '.join(BASELINE_METHODS)}")
            seconds = time.perf_counter() - t0
            out.append(
                TakeResult(
                    name,
                    take.name,
                    take.performer,
                    take.motion_class,
                    evaluate_take(take.truth, rot, name=take.name),
                    None,
                    seconds,
                )
            )
        return out


def _run_takes(
    db: MotionDatabase,
    takes: Sequence[PreparedTake],
    sensors: Sequence[str],
    settings: Mapping[str, object],
    methods: Sequence[str],
    baselines: Sequence[str],
    model: SensorErrorModel | None,
    seed: int,
    leave_take_out: bool,
    allow_overlap: bool,
    shared: _Baselines | None = None,
    progress: Callable[[], None] | None = None,
    reconstructors: dict[str, Reconstructor] | None = None,
) -> list[TakeResult]:
    """Every requested method and baseline on every take against ``db``
    (``reconstructors``: one per method, kept by the caller across calls with
    the same database, sensors and settings)."""
    shared = shared or _Baselines(db)
    out: list[TakeResult] = []
    reconstructors = {} if reconstructors is None else reconstructors
    for take in takes:
        signals = perturb_signals(take.signals, model, seed, take.name).select(list(sensors))
        fold_db, mask = without_take(db, take) if leave_take_out else (db, None)
        if baselines:
            out += shared.run(baselines, take, sensors, signals, mask, allow_overlap)
        for method in methods:
            reconstruct = method == METHODS[0]
            rec = None
            if fold_db is db:  # the same database for every take: keep one reconstructor per variant
                rec = reconstructors.get(method)
                if rec is None:
                    rec = reconstructors[method] = make_reconstructor(db, sensors, settings, reconstruct)
            out.append(reconstruct_take(fold_db, take, sensors, settings, reconstruct, signals, rec))
        if progress:
            progress()
    return out


# --------------------------------------------------------------------------- aggregation


def _summary_dict(s: Summary) -> dict:
    return {
        "mean_rms_cm": s.rms_cm,
        "mean_rms_reduced_cm": s.rms_reduced_cm,
        "angle_error_deg": s.angle_error_deg,
        "global_angle_error_deg": s.global_angle_error_deg,
        "jitter_m_s3": s.jitter_reconstructed,
        "frames": s.n_frames,
        "takes": s.n_takes,
    }


def _stats_totals(results: Sequence[TakeResult]) -> dict:
    """Counters summed over takes; ratio and seconds per frame over all frames."""
    totals = {k: 0 for k in STAT_KEYS}
    seconds = 0.0
    for r in results:
        for k in STAT_KEYS:
            totals[k] += int((r.stats or {}).get(k, 0))
        seconds += float((r.stats or {}).get("seconds_per_frame", 0.0)) * int(
            (r.stats or {}).get("frames", 0)
        )
    frames = max(totals["frames"], 1)
    totals["ratio"] = totals["reconstructed_frames"] / frames
    totals["seconds_per_frame"] = seconds / frames
    return totals


def _spread(values: Sequence[float]) -> dict:
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "sd": float("nan"), "min": float("nan"), "max": float("nan")}
    return {
        "mean": float(v.mean()),
        "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0,
        "min": float(v.min()),
        "max": float(v.max()),
    }


def fold_table(results: Sequence[TakeResult], key: Callable[[TakeResult], str] | None = None) -> dict:
    """Main metric of a set of take results: pooled over all frames, per
    fold (test performer), and mean/SD/min/max over the folds; optionally
    per group (``key``, e.g. the motion class) the same."""

    def block(rs: Sequence[TakeResult]) -> dict:
        pooled = summarize([r.metrics for r in rs])
        folds = {}
        for perf in sorted({r.performer for r in rs}):
            s = summarize([r.metrics for r in rs if r.performer == perf])
            folds[perf] = {
                "mean_rms_cm": s.rms_cm,
                "mean_rms_reduced_cm": s.rms_reduced_cm,
                "frames": s.n_frames,
            }
        return {
            **_summary_dict(pooled),
            "folds": folds,
            "across_folds": _spread([f["mean_rms_cm"] for f in folds.values()]),
        }

    out = block(results)
    if key is not None:
        out["groups"] = {
            g: block([r for r in results if key(r) == g]) for g in sorted({key(r) for r in results})
        }
    return out


@dataclass(eq=False)
class Evaluation:
    """Every method and baseline on the test takes of one database
    (:func:`evaluate_database`); :mod:`~sparsemocap.evaluation.report`
    turns it into ``metrics.json`` and ``report.md``."""

    method: str
    results: dict[str, list[TakeResult]]
    sensors: tuple[str, ...]
    settings: dict
    protocol: dict
    noise: dict | None
    wall_seconds: float
    failed: list[dict] = field(default_factory=list)
    workers: str = "this process"

    @property
    def main(self) -> list[TakeResult]:
        """The per-take results of the main method."""
        return self.results[self.method]

    def summary(self, method: str | None = None) -> Summary:
        """Frame-weighted summary over the takes of ``method`` (default: the main method)."""
        return summarize([r.metrics for r in self.results[method or self.method]])


def evaluate_database(
    db: MotionDatabase,
    files: Sequence[MocapFile],
    sensors: Sequence[str],
    settings: Mapping[str, object] | None = None,
    reconstruct: bool = True,
    protocol: str = "lopo",
    allow_overlap: bool = False,
    noise: str | None = None,
    misalignment_deg: float | None = None,
    seed: int = 0,
    compare: bool = True,
    baselines: Sequence[str] = BASELINE_METHODS,
    progress: ProgressCallback | None = None,
    runner: Runner | None = None,
) -> Evaluation:
    """Evaluate the reconstruction (and the baselines) on held-out takes.

    Args:
        db: the database.
        files: the test takes (with performer labels for ``lopo``).
        sensors: the sensor sites used as input.
        settings: Reconstructor keywords (:func:`reconstructor_settings`).
        reconstruct: the evaluated method uses acceleration reconstruction.
        protocol: ``lopo`` — refuse a test take whose performer is in ``db``
            unless ``allow_overlap``; ``loto`` — each take is reconstructed
            against ``db`` without its own clip (its performer may be in it).
        noise: a noise preset applied to the test signals (not the database).
        misalignment_deg: mounting error replacing the preset's.
        seed: base seed of the sensor errors (per take, see :func:`perturb_signals`).
        compare: also run the other variant (without / with reconstruction).
        baselines: which of :data:`BASELINE_METHODS` to run.
        runner: run the takes on local worker processes or Dask workers
            (:class:`~sparsemocap.parallel.Runner`; the database must be a
            directory they can open).  The numbers are those of a run in this
            process; a take that cannot be read is listed in ``failed`` and
            the others go on.

    Raises:
        SparsemocapError: a test take (or, under ``lopo`` without
            ``allow_overlap``, its performer) is in the database.
    """
    t_start = time.perf_counter()
    if protocol not in PROTOCOL_NAMES:
        raise SparsemocapError(f"unknown protocol {protocol!r}; expected one of {', '.join(PROTOCOL_NAMES)}")
    files = list(files)
    if not files:
        raise SparsemocapError("no test takes given")
    settings = reconstructor_settings(**(settings or {}))
    sensors = tuple(sensors)
    db.site_indices(sensors)
    loto = protocol == "loto"
    if not loto:
        check_held_out(db, files, allow_overlap=allow_overlap)
    model = perturbation_model(noise, misalignment_deg)
    main = METHODS[0] if reconstruct else METHODS[1]
    methods = [main] + ([m for m in METHODS if m != main] if compare else [])
    if runner is not None and (runner.uses_dask or runner.jobs > 1):
        results, performers, failed = _evaluate_on_workers(
            runner,
            db,
            files,
            sensors,
            settings,
            methods,
            list(baselines),
            model,
            seed,
            loto,
            allow_overlap or loto,
            progress,
        )
        return _evaluation(
            db,
            main,
            methods,
            baselines,
            results,
            sensors,
            settings,
            protocol,
            loto,
            allow_overlap,
            performers,
            model,
            seed,
            t_start,
            failed,
            runner,
        )
    takes = prepare_takes(
        files,
        db,
        sensors,
        orientation=bool(settings["orientation"]),
        angular_velocity=bool(settings["angular_velocity"]),
    )
    done = [0]

    def tick() -> None:
        done[0] += 1
        if progress:
            progress(done[0], len(takes), takes[done[0] - 1].name)

    if loto:
        for take in takes:
            _, mask = without_take(db, take)
            check_held_out(db, take.truth, mask=mask, allow_overlap=True)
    results = _run_takes(
        db,
        takes,
        sensors,
        settings,
        methods,
        list(baselines),
        model,
        seed,
        loto,
        allow_overlap or loto,
        _Baselines(db),
        tick,
    )
    return _evaluation(
        db,
        main,
        methods,
        baselines,
        results,
        sensors,
        settings,
        protocol,
        loto,
        allow_overlap,
        sorted({t.performer for t in takes}),
        model,
        seed,
        t_start,
    )


def _evaluation(
    db: MotionDatabase,
    main: str,
    methods: Sequence[str],
    baselines: Sequence[str],
    results: Sequence[TakeResult],
    sensors: tuple[str, ...],
    settings: dict,
    protocol: str,
    loto: bool,
    allow_overlap: bool,
    test_performers: list[str],
    model: SensorErrorModel | None,
    seed: int,
    t_start: float,
    failed: list[dict] | None = None,
    runner: Runner | None = None,
) -> Evaluation:
    by_method = {m: [r for r in results if r.method == m] for m in [*methods, *baselines]}
    proto = {
        "name": protocol,
        "description": (
            "leave one take out: each test take against the database without its own clip"
            if loto
            else "leave one performer out: no frame of a test performer in the database"
            if not allow_overlap
            else "performer overlap allowed (--allow-overlap): the database may hold the "
            "test performers' other takes"
        ),
        "allow_overlap": bool(allow_overlap or loto),
        "database": str(db.path),
        "database_frames": db.n_frames,
        "database_clips": len(db.clips),
        "database_performers": db.performers,
        "test_performers": test_performers,
    }
    noise_info = (
        None
        if model is None
        else {"model": model.name, "seed": int(seed), "misalignment_deg": model.misalignment_deg}
    )
    where = "this process" if runner is None else describe(runner.jobs, runner.scheduler, runner.dask_local)
    return Evaluation(
        main,
        by_method,
        sensors,
        settings,
        proto,
        noise_info,
        time.perf_counter() - t_start,
        list(failed or []),
        where,
    )


def _evaluate_on_workers(
    runner: Runner,
    db: MotionDatabase,
    files: Sequence[MocapFile],
    sensors: tuple[str, ...],
    settings: dict,
    methods: Sequence[str],
    baselines: Sequence[str],
    model: SensorErrorModel | None,
    seed: int,
    loto: bool,
    allow_overlap: bool,
    progress: ProgressCallback | None,
) -> tuple[list[TakeResult], list[str], list[dict]]:
    """Every take as one task (``_evaluate_take``); results in the order of ``files``."""
    if db.manifest.get("subset_of") or not (Path(db.path) / "manifest.json").is_file():
        raise SparsemocapError(f"{db.path}: workers need a database directory, not an in-memory subset")
    db_path = str(Path(db.path).resolve())
    frozen = tuple(sorted(settings.items()))
    tasks = [
        (db_path, f, sensors, frozen, tuple(methods), tuple(baselines), model, seed, loto, allow_overlap)
        for f in files
    ]
    out: list = [None] * len(tasks)
    for n, (i, result) in enumerate(runner.map(_evaluate_take, tasks), 1):
        out[i] = result
        if progress:
            progress(n, len(tasks), Path(files[i].path if isinstance(files[i], MocapFile) else files[i]).name)
    results = [r for o in out if not isinstance(o, dict) for r in o[0]]
    performers = sorted({o[1] for o in out if not isinstance(o, dict)})
    failed = [o for o in out if isinstance(o, dict)]
    if not results:
        lines = "; ".join(f"{f['file']}: {f['error']}" for f in failed[:5])
        raise SparsemocapError(f"no test take could be evaluated ({lines})")
    return results, performers, failed


def _evaluate_take(
    db_path: str,
    file: MocapFile,
    sensors: tuple[str, ...],
    settings: tuple[tuple[str, object], ...],
    methods: tuple[str, ...],
    baselines: tuple[str, ...],
    model: SensorErrorModel | None,
    seed: int,
    loto: bool,
    allow_overlap: bool,
) -> tuple[list[TakeResult], str] | dict:
    """Worker task: one test take, every method and baseline (the database,
    its baselines' caches and one reconstructor per method kept per process,
    as a run in one process keeps them).  An unreadable take gives
    ``{"file", "error"}``."""
    db = _worker_db(db_path)
    path = file.path if isinstance(file, MocapFile) else Path(file)
    try:
        inputs = _simulated_inputs(settings)
        take = prepare_takes([file], db, sensors, **inputs)[0]
    except (SparsemocapError, OSError, ValueError) as exc:
        return {"file": str(path), "error": f"{type(exc).__name__}: {exc}"}
    if loto:
        _, mask = without_take(db, take)
        check_held_out(db, take.truth, mask=mask, allow_overlap=True)
    shared = _WORKER["baselines"].setdefault(db_path, _Baselines(db))
    recs = _WORKER.setdefault("reconstructors", {}).setdefault((db_path, sensors, repr(settings)), {})
    results = _run_takes(
        db,
        [take],
        sensors,
        dict(settings),
        methods,
        baselines,
        model,
        seed,
        loto,
        allow_overlap,
        shared,
        None,
        recs,
    )
    return results, take.performer


# --------------------------------------------------------------------------- experiments


@dataclass(frozen=True)
class _Task:
    """One unit of work for a worker: a fold, a sensor set, a perturbation,
    the methods and baselines to run on the fold's takes."""

    fold: str
    db_path: str
    files: tuple[MocapFile, ...]
    sensors: tuple[str, ...]
    perturbation: str
    methods: tuple[str, ...]
    baselines: tuple[str, ...]
    settings: tuple[tuple[str, object], ...]
    seed: int
    leave_take_out: bool


_WORKER: dict = {"db": {}, "takes": {}, "baselines": {}}


def _worker_db(path: str) -> MotionDatabase:
    """The database at ``path``, opened once per worker process (again when
    it was rebuilt since: a worker outlives one run)."""
    st = (Path(path) / "manifest.json").stat()
    stamp = (st.st_ino, st.st_mtime_ns)
    cached = _WORKER["db"].get(path)
    if cached is None or cached[0] != stamp:
        for cache in (_WORKER["takes"], _WORKER["baselines"], _WORKER.get("reconstructors", {})):
            for key in [k for k in cache if k == path or (isinstance(k, tuple) and k[0] == path)]:
                del cache[key]
        cached = _WORKER["db"][path] = (stamp, MotionDatabase.open(path, verify=False))
    return cached[1]


def _run_task(task: _Task) -> tuple[_Task, list[TakeResult], float]:
    """Worker: run one task (databases and prepared takes cached per process).
    Returns the task, its results and the CPU seconds it took."""
    t0 = time.process_time()
    db = _worker_db(task.db_path)
    # with orientation (angular velocity) the takes carry their sensors'
    # simulated orientations (angular velocities)
    inputs = _simulated_inputs(task.settings)
    takes = []
    for f in task.files:
        key = (task.db_path, str(f.path), *inputs.values())
        if key not in _WORKER["takes"]:
            _WORKER["takes"][key] = prepare_takes([f], db, **inputs)[0]
        takes.append(_WORKER["takes"][key])
    shared = _WORKER["baselines"].setdefault(task.db_path, _Baselines(db))
    results = _run_takes(
        db,
        takes,
        task.sensors,
        dict(task.settings),
        task.methods,
        task.baselines,
        perturbation_model(task.perturbation),
        task.seed,
        task.leave_take_out,
        task.leave_take_out,
        shared,
    )
    return task, results, time.process_time() - t0


def _files_key(files: Sequence[MocapFile]) -> str:
    """A digest of the files a database is built from (path, size, mtime)."""
    h = hashlib.sha256(__version__.encode())
    for f in sorted(files, key=lambda f: str(f.path)):
        st = f.path.stat()
        h.update(
            f"{f.path.resolve()}|{st.st_size}|{st.st_mtime_ns}|{f.performer}|{f.motion_class}\n".encode()
        )
    return h.hexdigest()[:16]


def default_cache_dir() -> Path:
    """Where fold databases are cached: ``$SPARSEMOCAP_CACHE`` or the user
    cache directory (``platformdirs``) ``/evaluate``."""
    env = os.environ.get("SPARSEMOCAP_CACHE")
    if env:
        return Path(env) / "evaluate"
    import platformdirs

    return Path(platformdirs.user_cache_dir("sparsemocap")) / "evaluate"


class ExperimentRunner:
    """Folds, their databases and memoised runs for the paper's experiments.

    Args:
        data: mocap files/folders (e.g. ``../shared/data/hdm05``).
        protocol: ``lopo`` or ``loto``.
        cache: directory of the fold databases (built once, reused while
            the source files and the package version are unchanged).
        settings: Reconstructor keywords (:func:`reconstructor_settings`).
        seed: base seed of the sensor errors.
        jobs: worker processes (also used to build databases).
        log: called with progress lines (``None``: silent).
        progress: ``progress(done, total, what)`` per finished task.
    """

    def __init__(
        self,
        data: Sequence[str | os.PathLike],
        protocol: str = "lopo",
        cache: str | os.PathLike | None = None,
        settings: Mapping[str, object] | None = None,
        seed: int = 0,
        jobs: int = 1,
        labels: str | os.PathLike | None = None,
        log: Callable[[str], None] | None = None,
        progress: ProgressCallback | None = None,
        runner: Runner | None = None,
    ) -> None:
        if protocol not in PROTOCOL_NAMES:
            raise SparsemocapError(
                f"unknown protocol {protocol!r}; expected one of {', '.join(PROTOCOL_NAMES)}"
            )
        self.data = [Path(d) for d in data]
        self.protocol = protocol
        self.cache = Path(cache) if cache is not None else default_cache_dir()
        self.settings = reconstructor_settings(**(settings or {}))
        self.seed = int(seed)
        self.jobs = max(1, int(jobs))
        self.runner = runner or Runner(jobs=self.jobs)
        self.labels = labels
        self.log = log or (lambda _msg: None)
        self.progress = progress
        self.files = discover(self.data, labels=labels)
        if not self.files:
            raise SparsemocapError(f"no mocap files in {', '.join(map(str, self.data))}")
        self.folds = split_leave_one_performer_out(self.files)  # the test groups of both protocols
        self._db_paths: dict[str, str] = {}
        self._memo: dict[tuple, list[TakeResult]] = {}
        self.timings: dict[str, float] = {"database_seconds": 0.0}
        self.task_seconds: dict[tuple, float] = {}
        self.last_cpu_seconds = 0.0

    # -- databases -------------------------------------------------------------
    def _build(self, name: str, files: Sequence[MocapFile]) -> str:
        path = self.cache / f"{name}-{_files_key(files)}"
        if not (path / "manifest.json").is_file():
            t0 = time.perf_counter()
            self.log(f"building database {path.name} from {len(files)} takes")
            build_database(
                [str(f.path) for f in files],
                path,
                labels=self.labels,
                runner=self.runner,
                overwrite=path.exists(),
            )
            self.timings["database_seconds"] += time.perf_counter() - t0
        return str(path)

    def database_path(self, fold: str) -> str:
        """The database directory of a fold (built on first use)."""
        if fold not in self._db_paths:
            if self.protocol == "lopo":
                f = next(f for f in self.folds if f.name == fold)
                self._db_paths[fold] = self._build(f"without-{fold}", f.database)
            else:
                self._db_paths[fold] = self._build("all", self.files)
        return self._db_paths[fold]

    # -- runs ------------------------------------------------------------------
    def ensure(self, requests: Iterable[tuple[tuple[str, ...], str]], what: str = "") -> float:
        """Compute every ``(sensors, perturbation)`` run not yet memoised —
        both methods and the nearest neighbour for each, and the oracle floor
        and the mean pose once per fold — in parallel.  Returns the wall time."""
        t0 = time.perf_counter()
        tasks = []
        for sensors, perturbation in requests:
            key = (tuple(sensors), perturbation)
            if key in self._memo or any(
                t.sensors == key[0] and t.perturbation == perturbation for t in tasks
            ):
                continue
            for fold in self.folds:
                tasks.append(self._task(fold.name, key[0], perturbation, METHODS, ("nearest_neighbour",)))
        if ("oracle",) not in self._memo:
            for fold in self.folds:
                tasks.append(
                    self._task(fold.name, SENSOR_SETS[4], "ideal", (), ("oracle_floor", "mean_pose"))
                )
        self.last_cpu_seconds = 0.0
        if not tasks:
            return 0.0
        # longest first, so that two workers finish together
        tasks.sort(key=lambda t: -sum(f.path.stat().st_size for f in t.files) * (len(t.methods) + 0.3))
        where = describe(min(self.jobs, len(tasks)), self.runner.scheduler, self.runner.dask_local)
        self.log(f"{what or 'runs'}: {len(tasks)} tasks on {where}")
        collected: dict[tuple, list[TakeResult]] = {}
        for n, (task, results, seconds) in enumerate(self._execute(tasks), 1):
            key = (
                ("oracle",)
                if task.baselines == ("oracle_floor", "mean_pose")
                else (task.sensors, task.perturbation)
            )
            collected.setdefault(key, []).extend(results)
            self.task_seconds[(key, task.fold)] = seconds
            self.last_cpu_seconds += seconds
            if self.progress:
                self.progress(n, len(tasks), f"{task.fold} {len(task.sensors)}s {task.perturbation}")
        order = {f.path.stem: i for i, f in enumerate(f for fold in self.folds for f in fold.test)}
        for key, results in collected.items():
            self._memo[key] = sorted(results, key=lambda r: (order.get(r.name, 0), r.method))
        wall = time.perf_counter() - t0
        self.log(f"{what or 'runs'}: {wall:.0f} s wall, {self.last_cpu_seconds:.0f} s CPU in the workers")
        return wall

    def _task(
        self,
        fold: str,
        sensors: tuple[str, ...],
        perturbation: str,
        methods: Sequence[str],
        baselines: Sequence[str],
    ) -> _Task:
        f = next(x for x in self.folds if x.name == fold)
        return _Task(
            fold,
            self.database_path(fold),
            tuple(f.test),
            tuple(sensors),
            perturbation,
            tuple(methods),
            tuple(baselines),
            tuple(sorted(self.settings.items())),
            self.seed,
            self.protocol == "loto",
        )

    def _execute(self, tasks: Sequence[_Task]):
        """``_run_task`` of every task, as they finish (local processes or Dask workers)."""
        for _, result in self.runner.map(_run_task, [(t,) for t in tasks]):
            yield result

    def results(self, sensors: Sequence[str], perturbation: str = "ideal") -> dict[str, list[TakeResult]]:
        """``{method: [TakeResult]}`` of a run (computed if needed), with the
        oracle floor and mean pose (which depend on neither)."""
        key = (tuple(sensors), perturbation)
        self.ensure([key])
        out: dict[str, list[TakeResult]] = {}
        for r in self._memo[key] + self._memo[("oracle",)]:
            out.setdefault(r.method, []).append(r)
        return out

    # -- the experiments ----------------------------------------------------------
    def sensors_experiment(self) -> dict:
        """Experiment 1 (paper Fig. 3): error versus number of sensors, R and UR."""
        wall = self.ensure([(SENSOR_SETS[n], "ideal") for n in SENSOR_SETS], "sensor sweep")
        cpu = self.last_cpu_seconds
        rows = {}
        for n, sensors in SENSOR_SETS.items():
            res = self.results(sensors)
            rows[str(n)] = {
                "sensors": list(sensors),
                **{m: fold_table(res[m]) for m in (*METHODS, *BASELINE_METHODS)},
                "reconstruction": _stats_totals(res[METHODS[0]]),
            }
        return {"rows": rows, "wall_seconds": wall, "cpu_seconds": cpu}

    def classes_experiment(self, sensors: Sequence[str] = SENSOR_SETS[4]) -> dict:
        """Experiment 2 (paper Fig. 4): error per motion class, R and UR."""
        wall = self.ensure([(tuple(sensors), "ideal")], "4-sensor run")
        res = self.results(sensors)
        return {
            "sensors": list(sensors),
            "wall_seconds": wall,
            **{m: fold_table(res[m], key=lambda r: r.motion_class) for m in (*METHODS, *BASELINE_METHODS)},
        }

    def stats_experiment(self, sensors: Sequence[str] = SENSOR_SETS[4]) -> dict:
        """Experiment 3 (paper Table 1): reconstruction statistics per class."""
        wall = self.ensure([(tuple(sensors), "ideal")], "4-sensor run")
        res = self.results(sensors)[METHODS[0]]
        classes = sorted({r.motion_class for r in res})
        per_class = {}
        for c in classes:
            rs = [r for r in res if r.motion_class == c]
            per_class[c] = {
                **_stats_totals(rs),
                "ratio_across_folds": _spread(
                    [
                        _stats_totals([r for r in rs if r.performer == p])["ratio"]
                        for p in sorted({r.performer for r in rs})
                    ]
                ),
            }
        return {
            "sensors": list(sensors),
            "wall_seconds": wall,
            "per_class": per_class,
            "total": _stats_totals(res),
        }

    def per_frame_experiment(self, take: str | None = None, sensors: Sequence[str] = SENSOR_SETS[4]) -> dict:
        """Experiment 4 (paper Fig. 5): per-frame error of one take, R and UR
        (and the nearest neighbour and oracle floor).  Default take: the
        longest test take (most frames; ties by name)."""
        wall = self.ensure([(tuple(sensors), "ideal")], "4-sensor run")
        res = self.results(sensors)
        names = {r.name: r for r in res[METHODS[0]]}
        if take is None:
            take = sorted(names.values(), key=lambda r: (-r.n_frames, r.name))[0].name
        if take not in names:
            raise SparsemocapError(f"take {take!r} is not a test take; e.g. {sorted(names)[:3]}")
        series = {}
        for m in (*METHODS, "nearest_neighbour", "oracle_floor"):
            r = next(x for x in res[m] if x.name == take)
            series[m] = {
                "mean_rms_cm": r.metrics.rms_cm,
                "per_frame_rms_cm": [round(float(v), 4) for v in r.metrics.per_frame_rms_cm],
            }
        rec = names[take]
        return {
            "take": take,
            "performer": rec.performer,
            "motion_class": rec.motion_class,
            "frames": rec.n_frames,
            "fps": rec.metrics.fps,
            "sensors": list(sensors),
            "reconstruction": {
                k: rec.stats.get(k) for k in ("reconstructed_frames", "ratio", "reconstructed_paths")
            },
            "series": series,
            "wall_seconds": wall,
        }

    def robustness_experiment(self, sensors: Sequence[str] = SENSOR_SETS[4]) -> dict:
        """Experiment 5: sensor noise presets and 15° mounting error (with
        orientations also a fused IMU's orientation errors, ``bno085``)."""
        perturbations = PERTURBATIONS + (ORIENTATION_PERTURBATIONS if self.settings["orientation"] else ())
        wall = self.ensure([(tuple(sensors), p) for p in perturbations], "robustness")
        rows = {}
        for p in perturbations:
            res = self.results(sensors, p)
            model = perturbation_model(p)
            rows[p] = {
                "model": None if model is None else asdict(model),
                **{m: fold_table(res[m]) for m in (*METHODS, "nearest_neighbour")},
                "reconstruction": _stats_totals(res[METHODS[0]]),
            }
        oracle = self.results(sensors)
        return {
            "sensors": list(sensors),
            "seed": self.seed,
            "rows": rows,
            "wall_seconds": wall,
            "oracle_floor": fold_table(oracle["oracle_floor"]),
            "mean_pose": fold_table(oracle["mean_pose"]),
        }


def _load_average() -> list[float] | None:
    """1-, 5- and 15-minute load averages (other processes slow the runs down)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on every platform
        return None


def run_experiments(runner: ExperimentRunner, names: Sequence[str], take: str | None = None) -> dict:
    """Run the named experiments (:data:`EXPERIMENTS`) and return one JSON-ready
    document with the protocol, settings, folds, timings and each experiment's tables."""
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise SparsemocapError(f"unknown experiment(s) {unknown}; known: {', '.join(EXPERIMENTS)}, all")
    t0 = time.perf_counter()
    load_start = _load_average()
    doc: dict = {
        "schema": "sparsemocap-experiments/1",
        "package_version": __version__,
        "protocol": runner.protocol,
        "data": [str(d) for d in runner.data],
        "settings": _json_settings(runner.settings),
        "seed": runner.seed,
        "jobs": runner.jobs,
        "experiments": {},
    }
    fns = {
        "sensors": runner.sensors_experiment,
        "classes": runner.classes_experiment,
        "stats": runner.stats_experiment,
        "per-frame": lambda: runner.per_frame_experiment(take),
        "robustness": runner.robustness_experiment,
    }
    for name in EXPERIMENTS:  # fixed order: the sweep first, it holds the 4-sensor run
        if name in names:
            doc["experiments"][name] = fns[name]()
    doc["folds"] = {}
    res4 = runner._memo.get((SENSOR_SETS[4], "ideal")) or next(iter(runner._memo.values()))
    for fold in runner.folds:
        db = MotionDatabase.open(runner.database_path(fold.name), verify=False)
        doc["folds"][fold.name] = {
            "test_takes": len(fold.test),
            "test_frames": sum(
                r.n_frames for r in res4 if r.performer == fold.name and r.method == res4[0].method
            ),
            "database_frames": db.n_frames,
            "database_performers": db.performers,
            "database_note": (
                "built without the test performer"
                if runner.protocol == "lopo"
                else "all takes; each test take's own clip left out of its search"
            ),
        }
    doc["timing"] = {
        "wall_seconds": time.perf_counter() - t0,
        "database_build_seconds": runner.timings["database_seconds"],
        "task_cpu_seconds": sum(runner.task_seconds.values()),
        "cpu_count": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": _load_average(),
    }
    return doc
