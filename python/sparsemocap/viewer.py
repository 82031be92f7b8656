"""A live 3D view of skeletons in a local web page, with viser.

:class:`LiveView` serves a page (viser's own client, no network needed) and
shows what it is given with :meth:`LiveView.update`: one pose per track
(e.g. ground truth and reconstruction) and, optionally, sensor readings,
drawn as arrows at the sensor sites and plotted over the last seconds beside
the skeleton.  It keeps no clock of its own, so anything that produces poses
frame by frame can push them: :func:`play` for files (the ``sparsemocap
view`` command), a reconstruction loop (``reconstruct --view``) or a live
sensor stream later.

World is Y-up, metres.  viser is an optional dependency
(``pip install 'sparsemocap[view]'``).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .errors import SparsemocapError
from .render import COLORS, Track

__all__ = ["LiveView", "play", "free_port"]


def _rgb(color: str, decode: bool = False) -> tuple[int, int, int]:
    """``#rrggbb`` as an RGB tuple; with ``decode`` converted from sRGB to linear.

    viser's client treats colours as linear and encodes them to sRGB, so a
    colour comes out lighter than given (seen in a screenshot: #4c72b0 came
    out as #8facd4); decoding first brings the main colour back close to
    the one of the GIF and HTML views, and the undecoded colour serves as
    the lighter shade of the left side.
    """
    c = color.lstrip("#")
    rgb = [int(c[k : k + 2], 16) / 255.0 for k in (0, 2, 4)]
    if decode:
        rgb = [v / 12.92 if v <= 0.04045 else ((v + 0.055) / 1.055) ** 2.4 for v in rgb]
    return tuple(int(round(v * 255)) for v in rgb)  # type: ignore[return-value]


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on ``host`` right now."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class LiveView:
    """A viser server showing skeletons and sensor signals as they arrive.

    Args:
        parents: ``[J]`` parent indices (``-1`` root) shared by all tracks,
            or one array per track.
        labels: one name per track (their number fixes the number of tracks).
        colors: ``#rrggbb`` per track (default grey-blue, orange, …).
        host, port: where to serve (default ``127.0.0.1:8080``, this machine only).
        title: shown in the page's side panel.
        bounds: ``(lo, hi)`` ``[3]`` box the camera should frame and the
            floor grid cover; default a 4 m square around the origin.
        floor: floor height (default ``lo[1]`` of ``bounds``, else 0).
        history: seconds of sensor signal kept in the plot.
        names: node names (one list for all tracks or one per track); bones
            of the left side are then drawn in a lighter shade.
        verbose: let viser print its banner.

    Use as a context manager or call :meth:`close`.
    """

    def __init__(
        self,
        parents: Any,
        *,
        labels: Sequence[str] = ("motion",),
        colors: Sequence[str] | None = None,
        host: str = "127.0.0.1",
        port: int = 8080,
        title: str = "sparsemocap",
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
        floor: float | None = None,
        history: float = 5.0,
        names: Any = None,
        verbose: bool = False,
    ) -> None:
        try:
            import viser
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise SparsemocapError("the live view needs viser: pip install 'sparsemocap[view]'") from exc
        self.labels = list(labels)
        n = len(self.labels)
        if n == 0:
            raise SparsemocapError("LiveView needs at least one track label")
        per_track = isinstance(parents, (list, tuple)) and len(parents) > 0 and np.ndim(parents[0]) == 1
        if per_track and len(parents) != n:
            raise SparsemocapError(f"LiveView: {len(parents)} parent arrays for {n} tracks")
        self._parents = [np.asarray(parents[i] if per_track else parents, dtype=np.int64) for i in range(n)]
        self._bones = [np.stack([np.flatnonzero(p >= 0), p[p >= 0]], axis=1) for p in self._parents]
        self.colors = list(colors) if colors is not None else [COLORS[i % len(COLORS)] for i in range(n)]
        self.history = float(history)
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._signals: dict[str, deque] = {}
        self._plot = None
        self._arrows = None
        self._last_plot = 0.0
        try:
            self.server = viser.ViserServer(host=host, port=port, label=title, verbose=verbose)
        except OSError as exc:
            raise SparsemocapError(
                f"cannot serve the live view on {host}:{port}: {exc.strerror or exc}"
            ) from exc
        self.host, self.port = host, int(self.server.get_port())
        scene = self.server.scene
        scene.set_up_direction("+y")
        if bounds is None:
            lo, hi = np.array([-2.0, 0.0, -2.0]), np.array([2.0, 1.8, 2.0])
        else:
            lo, hi = np.asarray(bounds[0], float), np.asarray(bounds[1], float)
        floor = float(lo[1] if floor is None else floor)
        centre = (lo + hi) / 2
        size = float(max(hi[0] - lo[0], hi[2] - lo[2], 1.0)) + 1.0
        scene.add_grid(
            "/floor",
            width=size,
            height=size,
            plane="xz",
            cell_size=0.5,
            section_size=1.0,
            position=(float(centre[0]), floor, float(centre[2])),
        )
        radius = float(np.linalg.norm(hi - lo)) / 2 + 0.5
        cam = self.server.initial_camera
        cam.look_at = tuple(float(v) for v in centre)
        cam.position = (
            float(centre[0] + 1.2 * radius),
            float(centre[1] + 0.6 * radius),
            float(centre[2] + 2.0 * radius),
        )
        cam.up = (0.0, 1.0, 0.0)
        # Per track two line sets of one colour each (right/centre, and the
        # left side lighter): viser shades per-vertex colours differently.
        self._lines = []
        self._sides: list[list[np.ndarray]] = []
        for i in range(n):
            b = self._bones[i]
            left = np.zeros(len(self._parents[i]), dtype=bool)
            if names is not None:
                nm = names[i] if isinstance(names[0], (list, tuple)) else names
                left = Track(
                    np.zeros((1, len(nm), 3)), self._parents[i], 1.0, "", "#000000", tuple(nm)
                ).left_nodes()
            is_left = left[b[:, 0]]
            sides = [b[~is_left], b[is_left]]
            handles = []
            shades = (_rgb(self.colors[i], decode=True), _rgb(self.colors[i]))
            for k, (bones, color) in enumerate(zip(sides, shades)):
                if len(bones) == 0:
                    handles.append(None)
                    continue
                handles.append(
                    scene.add_line_segments(
                        f"/track{i}_{'left' if k else 'main'}",
                        points=np.zeros((len(bones), 2, 3), np.float32),
                        colors=color,
                        thickness=4.0,
                        thickness_units="screen",
                    )
                )
            self._lines.append(handles)
            self._sides.append(sides)
        gui = self.server.gui
        gui.add_markdown(
            f"**{title}**\n\n"
            + "  \n".join(
                f"<span style='color:{c}'>&#9632;</span> {lab}" for lab, c in zip(self.labels, self.colors)
            )
        )
        self._status = gui.add_markdown("waiting for frames…")
        self._frames = 0

    # ------------------------------------------------------------------ API

    @property
    def url(self) -> str:
        """Address of the page."""
        host = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        return f"http://{host}:{self.port}/"

    def update(
        self, positions: Any, sensors: Mapping[str, Any] | None = None, status: str | None = None
    ) -> None:
        """Show a new frame.

        Args:
            positions: ``[J, 3]`` (one track) or one ``[J, 3]`` per track,
                world metres; ``None`` for a track leaves it as it was.
            sensors: readings by sensor name: a ``[3]`` vector (m/s²), or
                ``(position [3], reading [3])`` to also draw it as an arrow
                at that position (0.02 m per m/s²).
            status: a line shown in the side panel (e.g. time and frame).
        """
        if isinstance(positions, np.ndarray) and positions.ndim == 2:
            positions = [positions]
        if len(positions) != len(self._lines):
            raise SparsemocapError(f"update: {len(positions)} poses for {len(self._lines)} tracks")
        with self._lock, self.server.atomic():
            for i, pos in enumerate(positions):
                if pos is None:
                    continue
                p = np.asarray(pos, dtype=np.float32)
                if p.shape != (len(self._parents[i]), 3):
                    raise SparsemocapError(
                        f"update: track {self.labels[i]!r} needs [{len(self._parents[i])}, 3] positions, "
                        f"got {p.shape}"
                    )
                for handle, bones in zip(self._lines[i], self._sides[i]):
                    if handle is not None:
                        handle.points = np.stack([p[bones[:, 0]], p[bones[:, 1]]], axis=1)
            if sensors:
                self._update_sensors(sensors)
            self._frames += 1
            self._status.content = status if status is not None else f"frame {self._frames}"

    def _update_sensors(self, sensors: Mapping[str, Any]) -> None:
        from viser import uplot

        now = time.monotonic() - self._t0
        arrows = []
        for name, value in sensors.items():
            if isinstance(value, (tuple, list)) and len(value) == 2 and np.ndim(value[0]) == 1:
                where, reading = np.asarray(value[0], float), np.asarray(value[1], float)
                arrows.append((where, where + 0.02 * reading))
            else:
                reading = np.asarray(value, float)
            buf = self._signals.setdefault(name, deque())
            buf.append((now, float(np.linalg.norm(reading))))
            while buf and now - buf[0][0] > self.history:
                buf.popleft()
        if arrows:
            pts = np.asarray(arrows, dtype=np.float32)
            if self._arrows is None or len(self._arrows.points) != len(pts):
                if self._arrows is not None:
                    self._arrows.remove()
                self._arrows = self.server.scene.add_line_segments(
                    "/sensors", points=pts, colors=(40, 160, 40), thickness=3.0, thickness_units="screen"
                )
            else:
                self._arrows.points = pts
        if now - self._last_plot < 0.1:  # redraw the plot at most 10 times a second
            return
        self._last_plot = now
        names = sorted(self._signals)
        t = np.array([x for x, _ in self._signals[names[0]]])
        data = [t - t[-1]]
        for nm in names:
            vals = np.array([v for _, v in self._signals[nm]])
            data.append(
                np.interp(t, [x for x, _ in self._signals[nm]], vals) if len(vals) != len(t) else vals
            )
        if self._plot is None or len(self._plot.data) != len(data):
            if self._plot is not None:
                self._plot.remove()
            series = [uplot.Series(label="t (s)")] + [
                uplot.Series(label=nm, stroke=COLORS[k % len(COLORS)], width=1.5)
                for k, nm in enumerate(names)
            ]
            self._plot = self.server.gui.add_uplot(
                data=tuple(data),
                series=tuple(series),
                title="|acceleration| (m/s²)",
                aspect=1.6,
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                legend=uplot.Legend(show=True),
            )
        else:
            self._plot.data = tuple(data)

    def close(self) -> None:
        """Stop the server (bounded: viser's stop joins its thread)."""
        self.server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def play(
    view: LiveView,
    tracks: Sequence[Track],
    *,
    speed: float = 1.0,
    loop: bool = True,
    stop_after: float | None = None,
) -> int:
    """Play ``tracks`` in ``view`` in real time on the clock of the first track.

    The side panel gets play/pause, a frame slider and a speed control.
    Returns the number of frames shown; ends after one pass when ``loop`` is
    false, after ``stop_after`` seconds when given, or on Ctrl-C (raised).
    """
    first = tracks[0]
    n = first.n_frames
    gui = view.server.gui
    playing = gui.add_checkbox("play", initial_value=True)
    slider = gui.add_slider("frame", min=0, max=max(n - 1, 1), step=1, initial_value=0)
    rate = gui.add_slider("speed", min=0.1, max=4.0, step=0.1, initial_value=float(speed))
    start = time.monotonic()
    shown = 0
    frame = 0.0
    last = time.monotonic()
    period = 1.0 / min(first.fps, 60.0)
    while True:
        now = time.monotonic()
        if stop_after is not None and now - start >= stop_after:
            return shown
        if playing.value:
            frame += (now - last) * first.fps * float(rate.value)
            if frame >= n:
                if not loop:
                    return shown
                frame %= n
            slider.value = int(frame)
        else:
            frame = float(slider.value)
        last = now
        k = int(frame)
        t_sec = k / first.fps
        poses = [tr.positions[min(int(round(t_sec * tr.fps)), tr.n_frames - 1)] for tr in tracks]
        view.update(poses, status=f"t = {t_sec:.2f} s, frame {k + 1}/{n}")
        shown += 1
        time.sleep(max(0.0, period - (time.monotonic() - now)))


def reconstruction_view(
    skeleton: Any,
    sensors: Sequence[str],
    *,
    label: str,
    title: str,
    port: int,
    pace_fps: float | None = None,
) -> tuple[LiveView, Any]:
    """A live view of a reconstruction and the ``on_frame(t, pose, reading)``
    callback that feeds it (``Reconstructor.run`` / ``sparsemocap stream``).

    The pose is drawn standing at its estimated root height; a frame without
    a path (non-finite cost) is not drawn. With ``pace_fps`` the callback
    waits so that frames appear in real time (an offline recording);
    ``None`` for a source that is already real time.
    """
    import math

    view = LiveView(skeleton.parents, labels=(label,), port=port, names=list(skeleton.names), title=title)
    start = time.perf_counter()

    def on_frame(t: int, pose: Any, reading: Any) -> None:
        if math.isfinite(float(pose.cost)):
            standing = pose.joint_positions.copy()
            standing[:, 1] += pose.root_translation[1]
            status = f"frame {t}  cost {pose.cost:.2f}"
            view.update(standing, sensors=dict(zip(sensors, reading)), status=status)
        if pace_fps:
            delay = start + (t + 1) / pace_fps - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    return view, on_frame
