"""GIF and HTML animations: frame counts, sizes, timing, embedded frames, no external URLs, CLI."""

from __future__ import annotations

import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap.cli import main
from sparsemocap.errors import SparsemocapError
from sparsemocap.forward_kinematics import motion_positions
from sparsemocap.mocap_files import load_motion
from sparsemocap.render import (
    COLORS,
    frames_json,
    make_scene,
    make_tracks,
    render_gif,
    render_html,
    render_positions,
)

PIL = pytest.importorskip("PIL.Image")
pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def takes(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    folder = tmp_path_factory.mktemp("hdm")
    return write_performer(folder, "bd", "walk", takes=2, n_frames=240)


@pytest.fixture(scope="module")
def motion(takes: list[Path]):
    return load_motion(takes[0])


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.scripts: dict[str, str] = {}
        self._in: str | None = None

    def handle_starttag(self, tag: str, attrs: list) -> None:
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag == "script":
            self._in = a.get("id", "inline")
            self.scripts.setdefault(self._in, "")

    def handle_endtag(self, tag: str) -> None:
        if tag == "script":
            self._in = None

    def handle_data(self, data: str) -> None:
        if self._in is not None:
            self.scripts[self._in] += data


def _parse(path: Path) -> tuple[_Page, dict, str]:
    text = path.read_text(encoding="utf-8")
    page = _Page()
    page.feed(text)
    page.close()
    return page, json.loads(page.scripts["motion-data"]), text


def _gif_info(path: Path) -> tuple[int, tuple[int, int], list[int]]:
    with PIL.open(path) as im:
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
        return im.n_frames, im.size, durations


def test_gif_frame_count_size_and_timing(motion, tmp_path: Path) -> None:
    out = render_gif([motion], tmp_path / "a.gif", fps=10, size=(320, 240))
    n, size, durations = _gif_info(out)
    # 240 frames at 120 fps last 239/120 s; at 10 fps that is 20 frames of 100 ms.
    assert n == 20
    assert size == (320, 240)
    assert set(durations) == {100}
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_gif_rate_is_lowered_to_fit_max_frames(motion, tmp_path: Path) -> None:
    out = render_gif([motion], tmp_path / "a.gif", fps=30, max_frames=6, size=(160, 120))
    n, _, durations = _gif_info(out)
    assert 5 <= n <= 6
    # the whole clip is still covered, in real time
    assert (n - 1) * durations[0] / 1000 <= motion.duration + durations[0] / 1000
    assert n * durations[0] / 1000 >= motion.duration


@pytest.mark.parametrize("fps, max_frames", [(15, 1000), (12.5, 240), (30, 20), (50, 7), (15, 1)])
def test_gif_delays_are_whole_centiseconds_and_cover_the_clip(fps: float, max_frames: int) -> None:
    from sparsemocap.render import Track

    track = Track(np.zeros((2400, 2, 3)), [-1, 0], 120.0, "a", "#000000")  # 20 s
    scene = make_scene([track], fps=fps, max_frames=max_frames, gif_timing=True)
    delay = 100 / scene.fps
    assert delay == pytest.approx(round(delay)) and delay >= 2
    assert scene.n_frames <= max_frames
    assert scene.n_frames / scene.fps >= track.duration  # the last frame is not cut off


def test_html_holds_frames_and_no_external_urls(takes: list[Path], tmp_path: Path) -> None:
    truth, other = load_motion(takes[0]), load_motion(takes[1])
    out = render_html([truth, other], tmp_path / "a.html", fps=20, labels=["ground truth", "reconstruction"])
    page, data, text = _parse(out)
    n = data["n_frames"]
    assert n == int(np.floor(max(truth.duration, other.duration) * 20 + 1e-9)) + 1
    assert len(data["times"]) == n
    assert [t["label"] for t in data["tracks"]] == ["ground truth", "reconstruction"]
    assert [t["color"] for t in data["tracks"]] == list(COLORS[:2])
    j = truth.skeleton.n_nodes
    for t in data["tracks"]:
        pos = np.asarray(t["positions"])
        assert pos.shape == (n, j, 3)
        assert pos.dtype.kind == "i"  # integer millimetres
        assert t["parents"] == truth.skeleton.parents.tolist()
    # Positions are the forward kinematics at the sampled frames, rounded to mm.
    fk = motion_positions(truth).positions
    idx = np.asarray(data["tracks"][0]["source_frames"])
    np.testing.assert_array_equal(np.asarray(data["tracks"][0]["positions"]), np.rint(fk[idx] * 1000))
    # Self-contained: no external resource of any kind.
    assert not re.search(r"https?://|//cdn|src=|<link", text, re.IGNORECASE)
    assert all("src" not in attrs and "href" not in attrs for _, attrs in page.tags)
    assert {"canvas", "input", "button"} <= {tag for tag, _ in page.tags}
    assert "getContext" in page.scripts["inline"]


def test_html_escapes_labels(motion, tmp_path: Path) -> None:
    out = render_html([motion], tmp_path / "a.html", labels=["</script><b>x"], title="a < b", max_frames=3)
    page, data, text = _parse(out)
    assert data["tracks"][0]["label"] == "</script><b>x"
    assert data["title"] == "a < b"
    assert "<b>" not in text


def test_raw_positions_side_by_side(motion, tmp_path: Path) -> None:
    pos = motion_positions(motion).positions
    recon = pos[::4] + 0.01  # e.g. a reconstruction at 30 fps
    out = render_positions(
        tmp_path / "r.html",
        [pos, recon],
        motion.skeleton.parents,
        [120.0, 30.0],
        labels=["truth", "recon"],
        layout="side",
    )
    _, data, _ = _parse(out)
    a = np.asarray(data["tracks"][0]["positions"])
    b = np.asarray(data["tracks"][1]["positions"])
    assert a.shape[0] == b.shape[0]
    # side by side: the second lies to the right of the first on screen, which is
    # +x when the camera looks across x, else -z
    assert a[..., 0].max() < b[..., 0].min() or b[..., 2].max() < a[..., 2].min()
    gif = render_positions(
        tmp_path / "r.gif", pos, motion.skeleton.parents, 120.0, max_frames=4, size=(160, 120)
    )
    assert _gif_info(gif)[0] <= 4


def test_framing_covers_every_frame(motion) -> None:
    scene = make_scene(make_tracks([motion]), fps=30, max_frames=100)
    pos = motion_positions(motion).positions
    assert np.all(scene.lo <= pos.min(axis=(0, 1)) + 1e-9)
    assert np.all(scene.hi >= pos.max(axis=(0, 1)) - 1e-9)
    assert scene.floor == pytest.approx(pos[..., 1].min())
    data = frames_json(scene)
    xmin, xmax, zmin, zmax, step = data["grid"]
    assert xmin <= data["bounds"][0][0] and xmax >= data["bounds"][1][0]
    assert zmin <= data["bounds"][0][2] and zmax >= data["bounds"][1][2] and step == 500


def test_bad_inputs(motion, tmp_path: Path) -> None:
    pos = motion_positions(motion).positions
    with pytest.raises(SparsemocapError, match="gif"):
        render_gif([motion], tmp_path / "a.png")
    with pytest.raises(SparsemocapError, match="parents"):
        render_html([pos], tmp_path / "a.html", source_fps=120)
    with pytest.raises(SparsemocapError, match="parents"):
        render_html([pos], tmp_path / "a.html", parents=[-1, 0], source_fps=120)
    with pytest.raises(SparsemocapError, match="NaN"):
        render_html([pos * np.nan], tmp_path / "a.html", parents=motion.skeleton.parents, source_fps=120)
    with pytest.raises(SparsemocapError, match="layout"):
        render_html([motion], tmp_path / "a.html", layout="diagonal")
    with pytest.raises(SparsemocapError, match="nothing"):
        render_html([], tmp_path / "a.html")
    assert not list(tmp_path.iterdir())


def test_cli_render_fixture(takes: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gif, page = tmp_path / "a.gif", tmp_path / "a.html"
    assert (
        main(
            [
                "render",
                str(takes[0]),
                "--compare",
                str(takes[1]),
                "--out",
                str(gif),
                "--fps",
                "5",
                "--size",
                "200x150",
                "--labels",
                "truth",
                "other",
                "-q",
            ]
        )
        == 0
    )
    n, size, _ = _gif_info(gif)
    assert size == (200, 150) and n == int(np.floor((240 + 17 - 1) / 120 * 5)) + 1
    assert main(["render", str(takes[0]), "--out", str(page), "--side-by-side", "--title", "T"]) == 0
    _, data, _ = _parse(page)
    assert data["title"] == "T" and len(data["tracks"]) == 1
    assert "wrote" in capsys.readouterr().err
    assert main(["render", str(takes[0]), "--out", str(tmp_path / "a.mp4")]) == 1
    assert main(["render", str(takes[0]), "--out", str(gif), "--labels", "a", "b"]) == 1


@pytest.mark.slow
def test_cli_render_real_hdm05(hdm05_dir: Path, tmp_path: Path) -> None:
    amcs = sorted((hdm05_dir / "amc").rglob("*.amc"))
    assert amcs
    take = amcs[0]
    page, gif = tmp_path / "real.html", tmp_path / "real.gif"
    assert main(["render", str(take), "--out", str(page), "-q"]) == 0
    _, data, _ = _parse(page)
    motion = load_motion(take)
    assert np.asarray(data["tracks"][0]["positions"]).shape[1:] == (motion.skeleton.n_nodes, 3)
    # a person: about 1.4-2.2 m tall in the first frame, standing on the floor
    first = np.asarray(data["tracks"][0]["positions"][0]) / 1000
    assert 1.2 < np.ptp(first[:, 1]) < 2.3
    assert abs(first[:, 1].min() - data["floor"] / 1000) < 0.3
    assert (
        main(
            [
                "render",
                str(take),
                "--compare",
                str(amcs[1]),
                "--out",
                str(gif),
                "--max-frames",
                "8",
                "--size",
                "320x240",
                "-q",
            ]
        )
        == 0
    )
    assert _gif_info(gif)[0] <= 8
