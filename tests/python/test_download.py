"""Downloads against a real HTTP server on 127.0.0.1: checksums, truncation, parse checks,
retries, nothing half-written in the cache, the registry, HDM05 archives and the CLI."""

from __future__ import annotations

import hashlib
import http.server
import io
import json
import re
import threading
import zipfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from mocap_fixtures import write_amc, write_asf

from sparsemocap import download as dl
from sparsemocap.cli import main
from sparsemocap.mocap_files import discover, load_motion


class _Server:
    """Serves ``routes[path] = (bytes, mode)`` with modes ``ok``, ``cut_once`` (the first
    request announces the full length but sends half and closes) and ``html``."""

    def __init__(self) -> None:
        self.routes: dict[str, tuple[bytes, str]] = {}
        self.hits: dict[str, int] = {}
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            timeout = 5

            def do_GET(self) -> None:
                path = self.path
                outer.hits[path] = outer.hits.get(path, 0) + 1
                if path not in outer.routes:
                    self.send_error(404)
                    return
                data, mode = outer.routes[path]
                self.send_response(200)
                self.send_header(
                    "Content-Type", "text/html" if mode == "html" else "application/octet-stream"
                )
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                if mode == "cut_once" and outer.hits[path] == 1:
                    self.wfile.write(data[: len(data) // 2])
                    self.close_connection = True
                    return
                self.wfile.write(data)

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/"
        self.thread = threading.Thread(
            target=self.httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )

    def __enter__(self) -> _Server:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)


@pytest.fixture
def server() -> Iterator[_Server]:
    with _Server() as s:
        yield s


@pytest.fixture(scope="module")
def mocap(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    d = tmp_path_factory.mktemp("src")
    asf = write_asf(d / "x.asf").read_bytes()
    amcs = {k: write_amc(d / f"{k}.amc", n_frames=30 + 5 * k).read_bytes() for k in range(1, 7)}
    return {"asf": asf, **{f"amc{k}": v for k, v in amcs.items()}}


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _cmu(take: str, data: bytes | None = None, *, known: bool) -> dl.RemoteFile:
    f = dl.cmu_files([take])[1]
    if known and data is not None:
        f = dl.RemoteFile(f.relpath, f.url_path, f.kind, f.source, _sha(data), len(data), f.skeleton)
    return f


def _leftovers(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.startswith(".")]


def test_good_corrupted_truncated_and_retry(server: _Server, mocap: dict[str, bytes], tmp_path: Path) -> None:
    good, corrupt, trunc_known, trunc_parse, flaky = (mocap[f"amc{k}"] for k in range(1, 6))
    broken = bytearray(corrupt)
    broken[len(broken) // 2] ^= 0x20
    server.routes = {
        "/subjects/02/02.asf": (mocap["asf"], "ok"),
        "/subjects/02/02_01.amc": (good, "ok"),
        "/subjects/02/02_02.amc": (bytes(broken), "ok"),
        "/subjects/02/02_03.amc": (trunc_known[: len(trunc_known) * 2 // 3], "ok"),
        "/subjects/02/02_04.amc": (trunc_parse[: len(trunc_parse) // 2 + 3], "ok"),
        "/subjects/02/02_05.amc": (flaky, "cut_once"),
    }
    asf = dl.cmu_files(["02_01"])[0]
    asf = dl.RemoteFile(asf.relpath, asf.url_path, "asf", "cmu", _sha(mocap["asf"]), len(mocap["asf"]))
    files = [
        asf,
        _cmu("02_01", good, known=True),
        _cmu("02_02", corrupt, known=True),
        _cmu("02_03", trunc_known, known=True),
        _cmu("02_04", None, known=False),
        _cmu("02_05", None, known=False),
    ]
    cache = tmp_path / "cache"
    results = dl.fetch_files(
        files, cache, base_url=server.url, retries=1, backoff=0, timeout=5, raise_on_error=False
    )
    status = {r.file.relpath.split("/")[-1]: r for r in results}
    assert status["02.asf"].status == "downloaded" and status["02.asf"].verified == "sha256"
    assert status["02_01.amc"].status == "downloaded" and status["02_01.amc"].verified == "sha256"
    assert status["02_02.amc"].status == "failed" and "SHA-256 mismatch" in status["02_02.amc"].error
    assert status["02_03.amc"].status == "failed" and "size mismatch" in status["02_03.amc"].error
    assert status["02_04.amc"].status == "failed" and "parse check failed" in status["02_04.amc"].error
    # the cut transfer was noticed (Content-Length) and retried
    assert status["02_05.amc"].status == "downloaded" and status["02_05.amc"].attempts == 2
    assert status["02_05.amc"].verified == "size+parse"
    assert server.hits["/subjects/02/02_02.amc"] == 2  # retried once, then given up
    folder = cache / "cmu" / "02"
    assert sorted(p.name for p in folder.iterdir()) == ["02.asf", "02_01.amc", "02_05.amc"]
    assert (folder / "02_01.amc").read_bytes() == good
    assert not _leftovers(cache)
    registry = dl.load_registry(cache)["files"]
    assert registry["cmu/02/02_01.amc"]["sha256"] == _sha(good)
    assert registry["cmu/02/02_01.amc"]["pinned"] is True
    assert registry["cmu/02/02_05.amc"]["pinned"] is False
    assert "cmu/02/02_02.amc" not in registry
    # The cached files load with the package's own reader.
    assert load_motion(folder / "02_01.amc").n_frames == 35

    # The server is repaired: a retry fetches the missing files, keeps the good ones.
    server.routes["/subjects/02/02_02.amc"] = (corrupt, "ok")
    server.routes["/subjects/02/02_03.amc"] = (trunc_known, "ok")
    server.routes["/subjects/02/02_04.amc"] = (trunc_parse, "ok")
    hits_before = dict(server.hits)
    results = dl.fetch_files(files, cache, base_url=server.url, retries=1, backoff=0, timeout=5)
    assert [r.status for r in results] == [
        "cached",
        "cached",
        "downloaded",
        "downloaded",
        "downloaded",
        "cached",
    ]
    assert server.hits["/subjects/02/02_01.amc"] == hits_before["/subjects/02/02_01.amc"]
    assert len(discover([cache / "cmu"])) == 5
    assert not _leftovers(cache)


def test_errors_are_raised_with_every_failure(
    server: _Server, mocap: dict[str, bytes], tmp_path: Path
) -> None:
    server.routes = {
        "/subjects/02/02.asf": (mocap["asf"], "ok"),
        "/subjects/02/02_01.amc": (b"<!DOCTYPE html><html><form>register first</form>" * 30, "html"),
    }
    with pytest.raises(dl.DownloadError) as err:
        dl.fetch_files(dl.cmu_files(["02_01", "02_09"]), tmp_path, base_url=server.url, retries=2, backoff=0)
    text = str(err.value)
    assert "web page" in text and "02_01.amc" in text
    assert "HTTP 404" in text and "02_09.amc" in text
    assert server.hits["/subjects/02/02_01.amc"] == 1  # a web page is not retried
    assert server.hits["/subjects/02/02_09.amc"] == 1  # nor a 404
    assert sorted(p.name for p in (tmp_path / "cmu" / "02").iterdir()) == ["02.asf"]
    # An AMC whose skeleton failed is not even requested.
    results = dl.fetch_files(
        dl.cmu_files(["05_01"]), tmp_path / "b", base_url=server.url, retries=0, raise_on_error=False
    )
    assert [r.status for r in results] == ["failed", "failed"]
    assert "skeleton" in results[1].error and "/subjects/05/05_01.amc" not in server.hits


def test_damaged_cache_file_is_fetched_again(
    server: _Server, mocap: dict[str, bytes], tmp_path: Path
) -> None:
    server.routes = {
        "/subjects/02/02.asf": (mocap["asf"], "ok"),
        "/subjects/02/02_01.amc": (mocap["amc1"], "ok"),
    }
    files = dl.cmu_files(["02_01"])
    dl.fetch_files(files, tmp_path, base_url=server.url)
    target = tmp_path / "cmu" / "02" / "02_01.amc"
    target.write_bytes(target.read_bytes()[:100])
    results = dl.fetch_files(files, tmp_path, base_url=server.url)
    assert [r.status for r in results] == ["cached", "downloaded"]
    assert target.read_bytes() == mocap["amc1"]


def test_cli_download_update_registry_and_pinning(
    server: _Server, mocap: dict[str, bytes], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    server.routes = {
        "/subjects/02/02.asf": (mocap["asf"], "ok"),
        "/subjects/02/02_01.amc": (mocap["amc1"], "ok"),
    }
    cache = tmp_path / "c"
    args = ["download", "cmu", "--takes", "02_01", "--url", server.url, "--dest", str(cache)]
    assert main(args + ["--update-registry"]) == 0
    out = capsys.readouterr()
    pinned = json.loads(out.out)
    assert pinned["cmu/02/02_01.amc"] == [_sha(mocap["amc1"]), len(mocap["amc1"])]
    assert "licence" in out.err and "downloaded" in out.err
    assert dl.load_registry(cache)["files"]["cmu/02/02_01.amc"]["pinned"] is True
    # The pinned hash now guards later downloads: a changed file is refused.
    (cache / "cmu" / "02" / "02_01.amc").unlink()
    server.routes["/subjects/02/02_01.amc"] = (mocap["amc2"], "ok")
    assert main(args + ["--retries", "0", "-q"]) == 1
    assert re.search(r"(size|SHA-256) mismatch", capsys.readouterr().err)
    assert not (cache / "cmu" / "02" / "02_01.amc").exists()
    assert not _leftovers(cache)


def test_cli_subjects_take_every_take(
    server: _Server, mocap: dict[str, bytes], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    server.routes = {
        "/subjects/07/07.asf": (mocap["asf"], "ok"),
        "/subjects/07/07_01.amc": (mocap["amc1"], "ok"),
        "/subjects/07/07_02.amc": (mocap["amc2"], "ok"),
    }
    monkeypatch.setenv(dl.ENV_URL, server.url)
    monkeypatch.setenv(dl.ENV_CACHE, str(tmp_path))
    assert dl.default_cache_dir() == tmp_path
    assert main(["download", "cmu", "--subjects", "7", "-q"]) == 0
    assert sorted(p.name for p in (tmp_path / "cmu" / "07").iterdir()) == ["07.asf", "07_01.amc", "07_02.amc"]
    assert server.hits["/subjects/07/07_03.amc"] == 1 and "/subjects/07/07_04.amc" not in server.hits


def _zip(members: dict[str, bytes], corrupt: bool = False) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    data = bytearray(buf.getvalue())
    if corrupt:  # flip a byte inside the first member's compressed data
        data[60] ^= 0xFF
    return bytes(data)


def test_hdm05_scene_archive(server: _Server, mocap: dict[str, bytes], tmp_path: Path) -> None:
    for p in dl.HDM05_PERFORMERS:
        server.routes[f"/asf/HDM_{p}.asf"] = (mocap["asf"], "ok")
    members = {"HDM_bd_01-01_01_120.amc": mocap["amc1"], "sub/HDM_dg_01-01_02_120.amc": mocap["amc2"]}
    server.routes["/01-01/HDM_01-01_amc.zip"] = (_zip(members, corrupt=True), "ok")
    files = dl.hdm05_files(scenes=["01-01"])
    results = dl.fetch_files(files, tmp_path, base_url=server.url, retries=0, raise_on_error=False)
    assert results[-1].status == "failed"
    assert "zip" in results[-1].error.lower() or "crc" in results[-1].error.lower()
    assert not (tmp_path / "hdm05" / "amc").exists() or not list((tmp_path / "hdm05" / "amc").rglob("*.amc"))
    server.routes["/01-01/HDM_01-01_amc.zip"] = (_zip(members), "ok")
    results = dl.fetch_files(files, tmp_path, base_url=server.url, retries=0)
    assert results[-1].status == "downloaded" and len(results[-1].paths) == 2
    found = discover([tmp_path / "hdm05" / "amc"])
    assert sorted(f.path.name for f in found) == sorted(Path(m).name for m in members)
    assert {f.performer for f in found} == {"bd", "dg"}
    assert load_motion(found[0]).n_frames in (35, 40)
    assert not _leftovers(tmp_path)
    # Cached archive: the extracted takes are checked too.
    assert dl.fetch_files(files, tmp_path, base_url=server.url)[-1].status == "cached"


def test_file_lists_and_urls(monkeypatch: pytest.MonkeyPatch) -> None:
    files = dl.cmu_files()
    names = [f.relpath for f in files]
    assert names[:3] == ["cmu/02/02.asf", "cmu/07/07.asf", "cmu/09/09.asf"]
    assert len(names) == 3 + len(dl.CMU_DEMO_TAKES)
    assert dl.cmu_files(["2_1"])[1].url_path == "subjects/02/02_01.amc"
    assert dl.cmu_files(["143_01"])[0].url_path == "subjects/143/143.asf"
    monkeypatch.delenv(dl.ENV_URL, raising=False)
    assert dl.base_url_for("cmu") == "http://mocap.cs.cmu.edu/"
    assert dl.base_url_for("cmu", "http://127.0.0.1:9/mirror") == "http://127.0.0.1:9/mirror/"
    with pytest.raises(dl.DownloadError):
        dl.base_url_for("cmu", "ftp://example")
    with pytest.raises(dl.SparsemocapError):
        dl.cmu_files(["walk"])
    with pytest.raises(dl.SparsemocapError):
        dl.hdm05_files(["xx"])
    assert [f.kind for f in dl.hdm05_files(scenes=["01-01"])] == ["asf"] * 5 + ["zip"]


def test_cli_list_needs_no_network(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["download", "cmu", "--list"]) == 0
    out = capsys.readouterr().out
    assert "http://mocap.cs.cmu.edu/subjects/02/02_01.amc" in out
    assert main(["download", "hdm05", "--scenes", "01-01", "--list"]) == 0
    assert "HDM_01-01_amc.zip" in capsys.readouterr().out
    assert main(["download", "cmu", "--scenes", "01-01"]) == 1
