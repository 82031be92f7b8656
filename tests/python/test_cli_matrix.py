"""Every command against hostile paths: one clear line, a non-zero status, no traceback.

Each command of ``sparsemocap --help`` has one row in :data:`COMMANDS`: an
argv template whose ``{role}`` fields are filled with good files made here
(tiny synthetic mocap, a database built from it, a simulated recording),
the roles that are inputs, and the role that is an output.  Each input is in
turn replaced by a missing path, a directory, an empty file, binary garbage
and a FIFO (which must not block), and each output by a path that cannot be written; the command must
exit non-zero with one line on stderr naming that path.  Adding a command is
one row (``test_every_command_has_a_row`` fails until it is added).
"""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from mocap_fixtures import write_performer

from sparsemocap.cli import build_parser, main


@dataclass(frozen=True)
class Command:
    """One row of the matrix.

    Attributes:
        argv: the command line; ``{role}`` fields are replaced by paths.
        inputs: roles that are input paths (each gets the bad-input cases).
        outputs: roles that are output paths (each gets the unwritable cases).
    """

    argv: str
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()


#: role -> suffix of its bad-input files; "dir" roles are folders.
SUFFIX = {"bvh": ".bvh", "amc": ".amc", "db": "", "rec": ".csv", "data": ""}

#: The matrix: one line per command (variants of a command are separate rows).
COMMANDS: dict[str, Command] = {
    "build-db": Command("build-db {out_dir} {bvh} -q", inputs=("bvh", "amc"), outputs=("out_dir",)),
    "demo": Command("demo {data} --out {out_dir} -q", inputs=("data",), outputs=("out_dir",)),
    "download": Command(
        "download cmu --takes 02_01 --dest {out_dir} --url http://127.0.0.1:9/ --retries 0 --timeout 2 -q",
        outputs=("out_dir",),
    ),
    "evaluate": Command(
        "evaluate --db {db} --out {out_dir} -k 8 -q {amc}", inputs=("db", "amc"), outputs=("out_dir",)
    ),
    "info": Command("info {db}", inputs=("db",)),
    "reconstruct": Command(
        "reconstruct --db {db} --input {rec} --out {out_bvh} -k 8 -q",
        inputs=("db", "rec"),
        outputs=("out_bvh",),
    ),
    "reconstruct --positions": Command(
        "reconstruct --db {db} --input {rec} --out {out_bvh} --positions {out_csv} -k 8 -q",
        outputs=("out_csv",),
    ),
    "render": Command("render {bvh} --out {out_gif} -q", inputs=("bvh", "amc"), outputs=("out_gif",)),
    "render html": Command("render {bvh} --out {out_html} -q", outputs=("out_html",)),
    "simulate": Command("simulate {amc} --out {out_csv}", inputs=("bvh", "amc"), outputs=("out_csv",)),
    "view": Command("view {bvh} --port 0 --stop-after 0", inputs=("bvh", "amc")),
}

BAD_INPUTS = ("missing", "directory", "empty", "garbage", "fifo")
BAD_OUTPUTS = ("missing folder", "inside a file", "a directory", "unwritable folder")
#: Output folders are created with their parents: a missing parent is fine there.
BAD_OUTPUT_DIRS = ("inside a file", "a directory", "unwritable folder")


def _subcommands() -> set[str]:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return set(action.choices)


def test_every_command_has_a_row() -> None:
    covered = {row.split()[0] for row in COMMANDS}
    assert _subcommands() <= covered, f"add a row to COMMANDS for {sorted(_subcommands() - covered)}"


# --------------------------------------------------------------- good files


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Good paths for every role: tiny synthetic mocap, a database, a recording."""
    from sparsemocap.bvh import write_bvh
    from sparsemocap.database import build_database
    from sparsemocap.mocap_files import load_motion

    root = tmp_path_factory.mktemp("matrix_good")
    data = root / "data"
    write_performer(data, "aa", "walk", takes=1, n_frames=240)
    amc = write_performer(data, "bb", "walk", takes=1, n_frames=120)[0]  # held out of the database
    bvh = root / "take.bvh"
    write_bvh(load_motion(amc), bvh)
    db = root / "db"
    build_database([data / "amc"], db, exclude_performers=["bb"])
    rec = root / "take.csv"
    assert main(["simulate", str(amc), "--out", str(rec)]) == 0
    return {"bvh": bvh, "amc": amc, "db": db, "rec": rec, "data": data}


def _outputs(root: Path) -> dict[str, Path]:
    return {
        "out_dir": root / "out",
        "out_bvh": root / "out.bvh",
        "out_csv": root / "positions.csv",
        "out_gif": root / "out.gif",
        "out_html": root / "out.html",
    }


def _bad_input(root: Path, role: str, kind: str) -> Path:
    path = root / f"bad-{kind}{SUFFIX[role]}"
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "fifo":  # a reader that opens it blocking hangs: the timeout fails the test
        os.mkfifo(path)
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(13).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return path


def _bad_output(root: Path, role: str, kind: str) -> Path:
    name = _outputs(root)[role].name
    if kind == "missing folder":
        return root / "no" / "such" / name
    if kind == "inside a file":
        (root / "afile").write_text("x")
        return root / "afile" / name
    if kind == "a directory":
        if role == "out_dir":  # a folder output: a plain file in its place
            (root / name).write_text("not a folder")
        else:
            (root / name).mkdir()
        return root / name
    # A folder nobody may write, root included (kernel file system).
    if not os.path.isdir("/proc/self"):
        pytest.skip("no /proc")
    return Path("/proc/self") / name


def _argv(row: Command, paths: dict[str, Path]) -> list[str]:
    return [part.format(**{k: str(v) for k, v in paths.items()}) for part in shlex.split(row.argv)]


def _check_one_line(rc: int, err: str, named: Path, within: Path | None = None) -> None:
    """One line, non-zero status, naming ``named`` (or, for an output, the
    folder of it that is the problem: an ancestor below ``within``)."""
    assert rc not in (0, None), err
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line, got:\n{err}"
    assert lines[0].startswith("sparsemocap "), lines[0]
    allowed = [named]
    if within is not None:
        allowed += [p for p in named.parents if within in p.parents]
    assert any(str(p) in lines[0] for p in allowed), lines[0]


INPUT_CASES = [
    (name, role, kind) for name, row in COMMANDS.items() for role in row.inputs for kind in BAD_INPUTS
]
OUTPUT_CASES = [
    (name, role, kind)
    for name, row in COMMANDS.items()
    for role in row.outputs
    for kind in (BAD_OUTPUT_DIRS if role == "out_dir" else BAD_OUTPUTS)
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("name", "role", "kind"), INPUT_CASES, ids=[" ".join(c) for c in INPUT_CASES])
def test_bad_input_is_one_line_naming_it(
    name: str, role: str, kind: str, good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    row = COMMANDS[name]
    paths = {**good, **_outputs(tmp_path)}
    bad = _bad_input(tmp_path, role, kind)
    paths[role] = bad
    if role in ("bvh", "amc"):  # one mocap slot, tried with both suffixes
        paths["bvh"] = paths["amc"] = bad
    capsys.readouterr()
    rc = main(_argv(row, paths))
    _check_one_line(rc, capsys.readouterr().err, bad)


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("name", "role", "kind"), OUTPUT_CASES, ids=[" ".join(c) for c in OUTPUT_CASES])
def test_unwritable_output_is_one_line_naming_it(
    name: str, role: str, kind: str, good: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    row = COMMANDS[name]
    paths = {**good, **_outputs(tmp_path)}
    bad = _bad_output(tmp_path, role, kind)
    paths[role] = bad
    before = sorted(p.name for p in tmp_path.iterdir())
    capsys.readouterr()
    rc = main(_argv(row, paths))
    _check_one_line(
        rc, capsys.readouterr().err, bad, within=tmp_path if tmp_path in bad.parents else Path("/proc")
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing left behind


def test_reconstruct_checks_outputs_before_the_work(
    good: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13, item 7: a bad --out must fail before the reconstruction runs."""
    from sparsemocap import reconstruction

    def must_not_run(*args: object, **kwargs: object) -> None:
        raise AssertionError("the reconstruction ran before the outputs were checked")

    monkeypatch.setattr(reconstruction.Reconstructor, "run", must_not_run)
    for out, positions in (
        (tmp_path / "nonexistent" / "x.bvh", None),
        (tmp_path, None),
        (tmp_path / "ok.bvh", tmp_path / "nonexistent" / "p.csv"),
    ):
        argv = ["reconstruct", "--db", str(good["db"]), "--input", str(good["rec"]), "--out", str(out), "-q"]
        if positions is not None:
            argv += ["--positions", str(positions)]
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert str(positions or out) in err and len(err.strip().splitlines()) == 1
    assert main(["reconstruct", "--db", str(good["db"]), "--input", str(good["rec"]), "--out",
                 str(tmp_path / "o.bvh"), "--units", "furlong", "-q"]) == 1  # fmt: skip
    assert "furlong" in capsys.readouterr().err


def test_write_failure_at_the_end_is_one_line(
    good: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A disk that fills up during the final write: one line, status 1, nothing half-written."""
    import errno

    from sparsemocap import bvh

    def full_disk(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp_path / "out.bvh"))

    monkeypatch.setattr(bvh, "write_bvh", full_disk)
    out = tmp_path / "out.bvh"
    argv = ["reconstruct", "--db", str(good["db"]), "--input", str(good["rec"]), "--out", str(out), "-k", "8"]
    rc = main([*argv, "-q"])
    err = capsys.readouterr().err
    assert rc == 1 and err == f"sparsemocap reconstruct: error: {out}: No space left on device\n"


def test_traceback_switch_shows_the_traceback(tmp_path: Path) -> None:
    """``--traceback`` (or SPARSEMOCAP_TRACEBACK=1) is for debugging: the real traceback."""
    missing = tmp_path / "absent.bvh"
    cmd = [sys.executable, "-m", "sparsemocap", "render", str(missing), "--out", str(tmp_path / "o.gif")]
    plain = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert plain.returncode == 1 and "Traceback" not in plain.stderr
    assert len(plain.stderr.strip().splitlines()) == 1 and str(missing) in plain.stderr
    with_flag = subprocess.run(
        cmd[:3] + ["--traceback"] + cmd[3:], capture_output=True, text=True, timeout=120
    )
    assert with_flag.returncode != 0 and "Traceback" in with_flag.stderr
    env = {**os.environ, "SPARSEMOCAP_TRACEBACK": "1"}
    with_env = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert with_env.returncode != 0 and "Traceback" in with_env.stderr
