"""``sparsemocap stream``: live reconstruction from sensors (or a replayed recording).

The loop reads frames from a *frame source* — anything with ``sites``
(site names, the order of a frame's rows), optionally ``orientation_sites``
(the sites that deliver orientations) and ``frames(fps, duration)``
yielding objects with ``time`` (s), ``values`` (``[S, 3]`` m/s², NaN for a
missing sensor), ``orientations`` (``[S, 4]`` x-first sensor → world
quaternions, NaN where unknown, or None) and ``health`` (site → ``"ok"`` /
``"dropped"`` / …): the rig of real devices
(:class:`sparsemocap.sensors.rig.SensorRig`, ``--config``) or
:class:`ReplaySource`, a recording played in real time (``--replay``).

Angular velocities (``angular_velocities``, ``[S, 3]`` rad/s in each
sensor's frame, NaN where unknown, or None; ``angular_velocity_sites``)
follow the same rule as orientations, below (``--no-angular-velocity``).

Orientations follow the rule of ``sparsemocap reconstruct``: when every
sensor used delivers them (the fused IMUs of a rig — WitMotion, BNO08x,
Xsens —, a recording's orientation columns) the search includes them, unless
``--no-orientation``; when only some do, the stream runs without them (with
a note).  The choice is made before the first frame, because a stream has
orientations at every frame or at none.  A frame whose orientation of a
sensor is missing (NaN, zero) counts that sensor as missing, as a NaN
acceleration does: held for short gaps, dropped after ``max_gap`` frames.
Each frame is calibrated (``--calibration``), reconstructed
(:class:`~sparsemocap.reconstruction.Reconstructor`), sent over UDP
(``--udp``, ``docs/network.md``) and kept for the BVH written at the end
(``--out``).  Ctrl-C (or SIGTERM) stops it cleanly: everything received is
written.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._options import add_frame_options

__all__ = [
    "register",
    "run",
    "StreamFrame",
    "ReplaySource",
    "StreamStats",
    "stream_loop",
    "use_angular_velocity",
    "use_orientation",
]


@dataclass
class StreamFrame:
    """One frame of a source (the fields of ``sensors.rig.RigFrame``)."""

    time: float
    values: np.ndarray
    orientations: np.ndarray | None = None
    health: dict[str, str] = field(default_factory=dict)
    angular_velocities: np.ndarray | None = None


class ReplaySource:
    """A recording played as a live source, paced in real time.

    Args:
        path: a recording (``.csv`` or ``.npz``, see the README).
        speed: playback speed (1 = real time; 0 = as fast as possible).
    """

    def __init__(self, path: str | Path, speed: float = 1.0) -> None:
        from ..recording import read_recording

        self.recording = read_recording(path)
        self.sites = self.recording.sites
        self.speed = float(speed)
        self.latency = 0.0

    @property
    def orientation_sites(self) -> tuple[str, ...]:
        """Sites with at least one orientation in the recording."""
        quats = self.recording.orientations
        if quats is None:
            return ()
        return tuple(s for i, s in enumerate(self.sites) if np.isfinite(quats[:, i]).all(axis=-1).any())

    @property
    def angular_velocity_sites(self) -> tuple[str, ...]:
        """Sites with at least one angular velocity in the recording."""
        rates = self.recording.angular_velocities
        if rates is None:
            return ()
        return tuple(s for i, s in enumerate(self.sites) if np.isfinite(rates[:, i]).all(axis=-1).any())

    def frames(self, fps: float, duration: float | None = None) -> Iterator[StreamFrame]:
        from ..resample import resample_orientations, resample_vectors

        rec = self.recording
        values, quats, rates = rec.values, rec.orientations, rec.angular_velocities
        if abs(rec.fps - fps) > 1e-6 * fps:
            values = resample_vectors(values, rec.fps, fps)
            if quats is not None:  # slerp, as `reconstruct` resamples them
                quats = resample_orientations(quats, rec.fps, fps, values.shape[0])
            if rates is not None:
                rates = resample_vectors(rates, rec.fps, fps, values.shape[0])
        start = time.perf_counter()
        for k in range(values.shape[0]):
            t = k / fps
            if duration is not None and t >= duration:
                return
            if self.speed > 0:
                delay = start + t / self.speed - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            row = values[k]
            health = {
                s: ("ok" if np.all(np.isfinite(row[i])) else "dropped") for i, s in enumerate(self.sites)
            }
            yield StreamFrame(
                t, row, None if quats is None else quats[k], health, None if rates is None else rates[k]
            )

    def close(self) -> None:
        pass


@dataclass
class StreamStats:
    """What the loop measured."""

    frames: int = 0
    wall_seconds: float = 0.0
    latencies_ms: list[float] = field(default_factory=list)
    health_counts: dict[str, dict[str, int]] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    interrupted: bool = False

    def summary(self) -> dict:
        lat = np.array(self.latencies_ms) if self.latencies_ms else np.zeros(1)
        return {
            "frames": self.frames,
            "wall_seconds": round(self.wall_seconds, 3),
            "fps": round(self.frames / self.wall_seconds, 2) if self.wall_seconds > 0 else None,
            "latency_ms_mean": round(float(lat.mean()), 3),
            "latency_ms_p95": round(float(np.percentile(lat, 95)), 3),
            "latency_ms_max": round(float(lat.max()), 3),
            "health": self.health_counts,
            "interrupted": self.interrupted,
        }


def _status_line(stats: StreamStats, t: float, fps: float, health: dict[str, str], extra: float) -> str:
    recent = stats.latencies_ms[-30:]
    lat = sum(recent) / max(len(recent), 1) + extra * 1000
    sensors = " ".join(f"{s}:{h}" for s, h in health.items())
    return f"t {t:7.2f} s  {stats.frames:6d} frames  {fps:5.1f} fps  latency {lat:6.1f} ms  {sensors}"


def stream_loop(
    source,
    reconstructor,
    fps: float,
    calibration=None,
    sender=None,
    on_frame=None,
    duration: float | None = None,
    status=None,
    status_interval: float = 0.5,
    orientation: bool = False,
    angular_velocity: bool = False,
) -> tuple[list, StreamStats]:
    """Run the live loop until the source ends, ``duration`` or Ctrl-C.

    Returns the poses (:class:`~sparsemocap.reconstruction.FramePose`) and
    the :class:`StreamStats`.  With ``orientation`` every frame's
    ``orientations`` (calibrated like the accelerations) go to the search;
    a frame without them counts every sensor's orientation as missing; the
    same with ``angular_velocity`` for the frames' ``angular_velocities``.
    ``status`` (a text stream) gets a status line every ``status_interval``
    seconds: frame rate, latency (processing time from frame arrival to pose
    sent, plus the source's own delay) and each sensor's health.
    """
    from ..errors import SensorError

    sites = tuple(source.sites)
    missing = [s for s in reconstructor.sensors if s not in sites]
    if missing:
        raise SensorError(f"the source has no sensor {missing} (it has {list(sites)})")
    order = [sites.index(s) for s in reconstructor.sensors]
    extra = _source_latency(source)
    stats = StreamStats(health_counts={s: {} for s in sites})
    poses = []
    start = time.perf_counter()
    last_status, last_frames = start, 0
    seen_warnings: set[str] = set()
    blank = _BlankOrientations(reconstructor) if orientation else None
    try:
        for frame in source.frames(fps, duration):
            arrived = time.perf_counter()
            values = np.asarray(frame.values, dtype=np.float64)
            if calibration is not None:
                values = calibration.apply(values, sites)
            quats = rates = None
            if orientation:
                quats = _frame_orientations(frame, sites, calibration)[order]
            if angular_velocity:
                rates = _frame_angular_velocities(frame, sites, calibration)[order]
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if blank is not None and quats is not None:
                    blank.check(values[order], quats)
                try:
                    pose = reconstructor.push(values[order], quats, rates)
                except SensorError:
                    # no sensor has delivered yet: nothing to reconstruct
                    pose = None
            for w in caught:
                text = str(w.message)
                stats.warnings.append(text)
                if status is not None and text not in seen_warnings:
                    print(f"sparsemocap stream: warning: {text}", file=status)
                seen_warnings.add(text)
            if pose is None:
                continue
            if sender is not None:
                sender.send_frame(pose.rotations, pose.root_translation)
            poses.append(pose)
            stats.frames += 1
            now = time.perf_counter()
            stats.latencies_ms.append((now - arrived) * 1000.0)
            for s, h in frame.health.items():
                counts = stats.health_counts.setdefault(s, {})
                key = h.split(":")[0]
                counts[key] = counts.get(key, 0) + 1
            if on_frame is not None:
                on_frame(stats.frames - 1, pose, values[order])
            if status is not None and now - last_status >= status_interval:
                rate = (stats.frames - last_frames) / (now - last_status)
                print(_status_line(stats, frame.time, rate, frame.health, extra), file=status, flush=True)
                last_status, last_frames = now, stats.frames
    except KeyboardInterrupt:
        stats.interrupted = True
    stats.wall_seconds = time.perf_counter() - start
    return poses, stats


def _frame_input(frame, field: str, width: int, sites: Sequence[str], what: str) -> np.ndarray:
    """A frame's optional ``[S, width]`` input ``frame.<field>``: all NaN when
    the frame has none; a SensorError for a wrong shape."""
    given = getattr(frame, field, None)
    if given is None:
        return np.full((len(sites), width), np.nan)
    values = np.asarray(given, dtype=np.float64)
    if values.shape != (len(sites), width):
        from ..errors import SensorError

        raise SensorError(f"frame {what} must have shape [{len(sites)}, {width}], got {values.shape}")
    return values


def _frame_orientations(frame, sites: Sequence[str], calibration) -> np.ndarray:
    """``[S, 4]`` site orientations of a frame: NaN where unknown (a frame
    without any is all NaN), turned by the calibration's mounting rotation."""
    quats = _frame_input(frame, "orientations", 4, sites, "orientations")
    if calibration is not None:
        # the calibration maps site -> sensor coordinates (R_mount); the
        # accelerations are turned by R_mountᵀ, the orientations to q · R_mount
        quats = calibration.apply_orientations(quats, sites)
    return quats


def _frame_angular_velocities(frame, sites: Sequence[str], calibration) -> np.ndarray:
    """``[S, 3]`` site angular velocities of a frame (rad/s, site frame): NaN
    where unknown (a frame without any is all NaN), turned by the
    calibration's mounting rotation like the accelerations."""
    rates = _frame_input(frame, "angular_velocities", 3, sites, "angular velocities")
    if calibration is not None:
        rates = calibration.apply_angular_velocities(rates, sites)
    return rates


class _BlankOrientations:
    """Warns once per sensor that delivers accelerations but no orientation
    for longer than the reconstructor holds a gap (it is then dropped)."""

    def __init__(self, reconstructor) -> None:
        self.sensors = tuple(reconstructor.sensors)
        self.max_gap = int(getattr(reconstructor, "max_gap", 0) or 0)
        self.run = np.zeros(len(self.sensors), dtype=np.int64)
        self.warned: set[str] = set()

    def check(self, values: np.ndarray, quats: np.ndarray) -> None:
        finite = np.isfinite(values).all(axis=1)
        norms = np.linalg.norm(quats, axis=1)
        good = np.isfinite(norms) & (norms > 1e-6)
        self.run = np.where(finite & ~good, self.run + 1, 0)
        for i in np.flatnonzero(self.run > self.max_gap):
            name = self.sensors[i]
            if name not in self.warned:
                self.warned.add(name)
                warnings.warn(
                    f"sensor {name!r} delivers accelerations but no orientation: it counts as "
                    "missing in a search with orientations (--no-orientation to ignore them)",
                    stacklevel=2,
                )


def _use_input(
    have: Sequence[str], sensors: Sequence[str], off: bool, one: str, what: str, flag: str
) -> tuple[bool, str | None]:
    """The rule of ``sparsemocap reconstruct`` for an optional input
    (``one``, plural ``what``): yes when every sensor used delivers it (``have``) and
    not ``off``; no, with a note, when only some do."""
    if off or not any(s in have for s in sensors):
        return False, None
    lacking = [s for s in sensors if s not in have]
    if lacking:
        return False, f"sensor(s) {lacking} deliver no {one}; streaming without {what}"
    return True, f"searching with the sensors' {what} ({flag} to ignore them)"


def use_angular_velocity(
    source, sensors: Sequence[str], no_angular_velocity: bool = False
) -> tuple[bool, str | None]:
    """Whether to stream with angular velocities (``source.angular_velocity_sites``:
    the sensors with a gyroscope), and a note for the user."""
    have = tuple(getattr(source, "angular_velocity_sites", ()) or ())
    return _use_input(
        have, sensors, no_angular_velocity, "angular velocity", "angular velocities", "--no-angular-velocity"
    )


def use_orientation(source, sensors: Sequence[str], no_orientation: bool = False) -> tuple[bool, str | None]:
    """Whether to stream with orientations (``source.orientation_sites``), and a note for the user."""
    have = tuple(getattr(source, "orientation_sites", ()) or ())
    return _use_input(have, sensors, no_orientation, "orientation", "orientations", "--no-orientation")


# --------------------------------------------------------------------------- command line


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stream",
        help="live reconstruction from sensors (or a replayed recording)",
        description="Read the sensors of a rig (--config sensors.toml) or replay a recording in real "
        "time (--replay rec.csv), apply a calibration, reconstruct each frame online and write the "
        "motion as BVH on exit and/or send it over UDP (docs/network.md). Shows frame rate, latency "
        "and per-sensor health on stderr. Stop with Ctrl-C: everything received is written.",
    )
    p.add_argument("--db", required=True, metavar="DB_DIR", help="motion database directory")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", metavar="SENSORS.toml", help="sensor rig configuration (see the README)")
    src.add_argument("--replay", metavar="REC", help="play a recording (.csv or .npz) as a live source")
    p.add_argument("--speed", type=float, default=1.0, help="replay speed (1 = real time, 0 = no pacing)")
    p.add_argument("--out", metavar="OUT.bvh", help="BVH file written when the stream ends")
    p.add_argument("--udp", metavar="HOST:PORT", help="send every pose as a UDP datagram to HOST:PORT")
    p.add_argument("--calibration", metavar="FILE", help="calibration file (sparsemocap calibrate)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--sensors",
        default=None,
        help="comma-separated sensors to use (default: every source sensor the database has)",
    )
    p.add_argument("--mode", choices=("select", "optimise"), default="select", help="pose synthesis")
    p.add_argument(
        "-k",
        type=int,
        default=None,
        help="nearest neighbours per frame (default: the ReconstructorConfig's, 1024)",
    )
    p.add_argument("--window", type=int, default=8, help="graph window w in frames (default: 8)")
    p.add_argument(
        "--prepare-dropouts",
        action="store_true",
        help="build the search of every subset without one sensor in the background, so that a "
        "sensor dropping out does not stall the stream while its tree is built (one k-d tree "
        "each: memory)",
    )
    add_frame_options(p)
    p.add_argument("--units", default="cm", help="length unit of the BVH written (default: cm)")
    p.add_argument(
        "--no-orientation",
        action="store_true",
        help="ignore the sensors' orientations (by default, when every sensor used delivers them — "
        "fused IMUs: WitMotion, BNO08x, Xsens; a recording's orientation columns — the search "
        "includes each sensor's orientation in the body heading frame)",
    )
    p.add_argument(
        "--no-angular-velocity",
        action="store_true",
        help="ignore the sensors' angular velocities (by default, when every sensor used has a "
        "gyroscope — WitMotion, BNO08x, Xsens, an MPU-6050 board; a recording's angular-velocity "
        "columns — the search includes them)",
    )
    p.add_argument("--view", action="store_true", help="live 3D view in a local web page (viser)")
    p.add_argument("--port", type=int, default=8080, help="port of the live view (default: 8080)")
    p.add_argument("--quiet", "-q", action="store_true", help="no status lines, no summary")
    p.set_defaults(func=run)


def _open_source(args: argparse.Namespace):
    if args.replay:
        return ReplaySource(args.replay, speed=args.speed)
    from ..errors import SensorError

    try:
        from ..sensors.rig import SensorRig
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise SensorError(f"reading sensors needs sparsemocap.sensors.rig: {exc}") from None
    rig = SensorRig.from_config(args.config)
    rig.start()
    return rig


def _source_latency(source) -> float:
    """The source's own delay (the rig builds a frame ``latency`` s after its instant)."""
    config = getattr(source, "config", None)
    return float(getattr(config, "latency", 0.0) or getattr(source, "latency", 0.0) or 0.0)


def _frames_motion(db, poses: Sequence, name: str):
    from ..skeleton import Motion

    return Motion(
        db.skeleton,
        db.fps,
        np.stack([p.root_translation for p in poses]),
        np.stack([p.rotations for p in poses]),
        name=name,
        source=name,
    )


def run(args: argparse.Namespace) -> int:
    from ..bvh import write_bvh
    from ..database import MotionDatabase
    from ..errors import SensorError
    from ..reconstruction import Reconstructor
    from ..sensors.calibration import RigCalibration
    from ._outputs import check_output_file

    if args.out:  # before any sensor is opened (issue 13, item 7)
        check_output_file(args.out, "--out")
    db = MotionDatabase.open(args.db)
    calibration = RigCalibration.load(args.calibration) if args.calibration else None
    sender = view = None
    status = None if args.quiet else sys.stderr
    source = _open_source(args)
    # SIGTERM stops like Ctrl-C: the BVH is still written (signals can only
    # be handled in the main thread; run from another thread, it is left alone)
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt) if main_thread else None
    try:
        if args.sensors:
            sensors = [s.strip() for s in args.sensors.split(",") if s.strip()]
        else:
            sensors = [s for s in source.sites if s in db.site_names]
        if not sensors:
            raise SensorError(f"none of the source's sensors {list(source.sites)} is in the database")
        rec = Reconstructor(
            db,
            sensors,
            k=args.k,
            window=args.window,
            mode=args.mode,
            search_budget=args.search_budget,
            smoothing_spread=args.smoothing_spread,
        )
        oriented, note = use_orientation(source, sensors, args.no_orientation)
        angular, angular_note = use_angular_velocity(source, sensors, args.no_angular_velocity)
        for text in (note, angular_note):
            if text is not None and status is not None:
                print(f"sparsemocap stream: {text}", file=status)
        if args.prepare_dropouts:
            # the trees of the subsets without one sensor, built beside the stream
            # (Reconstructor.prepare is the one call that may run on another thread)
            threading.Thread(
                target=rec.prepare_dropouts, args=(oriented, angular), name="prepare-dropouts", daemon=True
            ).start()
        if args.udp:
            from ..network import UdpSender, parse_address

            host, port = parse_address(args.udp)
            sender = UdpSender(host, port, db.skeleton, db.fps)
        on_frame = None
        if args.view:
            view, on_frame = _live_view(args, db, rec)
        if status is not None:
            print(
                f"sparsemocap stream: {len(sensors)} sensors {sensors} at {db.fps:g} fps"
                + (f", UDP to {args.udp}" if args.udp else "")
                + "; Ctrl-C to stop",
                file=status,
            )
        poses, stats = stream_loop(
            source,
            rec,
            db.fps,
            calibration,
            sender,
            on_frame,
            args.duration,
            status=status,
            orientation=oriented,
            angular_velocity=angular,
        )
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
        source.close()
        if sender is not None:
            sender.close()
        if view is not None:
            view.close()
    if args.out:
        if poses:
            write_bvh(_frames_motion(db, poses, Path(args.out).stem), args.out, units=args.units)
        elif status is not None:
            print("sparsemocap stream: no frame reconstructed; nothing written", file=status)
    if not args.quiet:
        summary = stats.summary()
        summary.update(
            sensors=list(rec.sensors),
            orientation=oriented,
            angular_velocity=angular,
            out=args.out,
            udp=args.udp,
        )
        if sender is not None:
            summary.update(udp_datagrams=sender.sent, udp_errors=sender.errors)
        stats_rec = rec.stats
        summary["seconds_per_frame"] = stats_rec.get("seconds_per_frame")
        summary["ratio"] = stats_rec.get("ratio")
        print(json.dumps(summary, indent=2))
    return 0


def _raise_interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _live_view(args: argparse.Namespace, db, rec):
    """A viser view and the per-frame callback that feeds it (the source is real time)."""
    from ..viewer import reconstruction_view

    view, on_frame = reconstruction_view(
        db.skeleton, rec.sensors, label="stream", title="sparsemocap stream", port=args.port
    )
    print(f"sparsemocap stream: live view at {view.url}", file=sys.stderr)
    return view, on_frame
