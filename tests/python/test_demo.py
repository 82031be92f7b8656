"""``sparsemocap demo`` on the real HDM05 data: every output exists and is valid."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path

import pytest
from PIL import Image

from sparsemocap.bvh import read_bvh
from sparsemocap.cli import main
from sparsemocap.demo import choose_take
from sparsemocap.errors import SparsemocapError
from sparsemocap.mocap_files import discover


class _Scripts(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.scripts: list[str] = []
        self._in = False

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self._in = tag == "script"

    def handle_endtag(self, tag: str) -> None:
        self._in = False

    def handle_data(self, data: str) -> None:
        if self._in:
            self.scripts.append(data)


@pytest.mark.slow
def test_demo_on_hdm05(
    hdm05_dir: Path, hdm05_db_without_bd: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "demo"
    take = "HDM_bd_jogLeftCircle4StepsRstart_001_120"
    assert (
        main(
            [
                "demo",
                str(hdm05_dir),
                "--out",
                str(out),
                "--db",
                str(hdm05_db_without_bd),
                "--take",
                take,
                "-q",
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "mean RMS error" in printed and "performer bd held out" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["take"] == take and summary["performer_held_out"] == "bd"
    assert "bd" not in summary["database_performers"]
    assert 0 < summary["mean_rms_cm"] < summary["baselines_cm"]["mean_pose"]
    motion = read_bvh(out / "reconstruction.bvh")
    assert motion.n_frames == summary["frames"]
    with Image.open(out / "comparison.gif") as gif:
        assert gif.n_frames > 10 and gif.size[0] > 300
    parser = _Scripts()
    parser.feed((out / "comparison.html").read_text(encoding="utf-8"))
    assert any('"ground truth"' in s and '"reconstruction"' in s for s in parser.scripts)
    with Image.open(out / "per_frame_error.png") as png:
        assert png.format == "PNG" and png.size[0] > 400


def test_choose_take_needs_two_performers(tmp_path: Path) -> None:
    from mocap_fixtures import write_performer

    write_performer(tmp_path, "aa", "walk", takes=2)
    files = discover([tmp_path])
    with pytest.raises(SparsemocapError, match="at least two performers"):
        choose_take(files)
    write_performer(tmp_path, "bb", "walk", takes=1)
    files = discover([tmp_path])
    assert choose_take(files).performer == "aa"
    assert choose_take(files, performer="bb").performer == "bb"
    with pytest.raises(SparsemocapError, match="not among"):
        choose_take(files, take="nope")
