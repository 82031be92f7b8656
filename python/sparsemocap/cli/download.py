"""``sparsemocap download``: fetch public mocap takes (CMU, HDM05) into the verified cache."""

from __future__ import annotations

import argparse
import json
import sys
import urllib.parse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "download",
        help="download public mocap takes (CMU or HDM05) into a verified local cache",
        description="Download motion capture takes from the official CMU or HDM05 sites into a cache "
        "(default: the user cache directory, or $SPARSEMOCAP_CACHE). Each file is written "
        "to a temporary name, checked (size, SHA-256 where known, otherwise a parse with "
        "sparsemocap's own reader) and only then renamed into place; failed transfers are "
        "retried and reported, never kept. Without --takes/--subjects/--scenes, CMU "
        "downloads the small fixed demo set. HDM05's site asks for a form first and may "
        "refuse scripted downloads.",
    )
    p.add_argument("source", choices=["cmu", "hdm05"], help="which database")
    p.add_argument(
        "--subjects",
        nargs="+",
        metavar="ID",
        help="CMU: every take of these subjects (e.g. 02 07); HDM05: these performers' "
        "skeletons (bd bk dg mm tr)",
    )
    p.add_argument("--takes", nargs="+", metavar="NN_TT", help="CMU: these takes, e.g. 02_01 09_01")
    p.add_argument(
        "--scenes",
        nargs="+",
        metavar="SCENE",
        help="HDM05: AMC archives of these scenes (e.g. 01-01), extracted into amc/<scene>/",
    )
    p.add_argument("--dest", metavar="DIR", help="cache folder (default: the user cache directory)")
    p.add_argument(
        "--url",
        metavar="BASE",
        help="base URL instead of the official site (a mirror; also $SPARSEMOCAP_DOWNLOAD_URL)",
    )
    p.add_argument("--retries", type=int, default=2, help="further attempts after a failure (default 2)")
    p.add_argument("--timeout", type=float, default=60.0, help="seconds per network operation (default 60)")
    p.add_argument(
        "--update-registry",
        action="store_true",
        help="pin the SHA-256 of every verified file in the cache registry (later downloads "
        "must match) and print the entries",
    )
    p.add_argument("--list", action="store_true", help="print the files that would be fetched and exit")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no per-file lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from .. import download as dl
    from ..errors import SparsemocapError
    from ..progress import tqdm_progress

    if args.retries < 0:
        raise SparsemocapError("--retries must be 0 or more")
    dest = Path(args.dest) if args.dest else dl.default_cache_dir()
    source = dl.SOURCES[args.source]
    if args.source == "cmu":
        if args.scenes:
            raise SparsemocapError("--scenes is for hdm05; CMU uses --takes or --subjects")
        files = dl.cmu_files(args.takes) if (args.takes or not args.subjects) else []
    else:
        if args.takes:
            raise SparsemocapError("--takes is for cmu; HDM05 uses --scenes and --subjects")
        files = dl.hdm05_files(args.subjects, args.scenes or ())
    if args.list:
        for f in files:
            print(
                f"{f.relpath}\t{urllib.parse.urljoin(dl.base_url_for(f.source, args.url), f.url_path)}"
                f"\t{f.description}"
            )
        if args.source == "cmu" and args.subjects:
            print(
                f"(and every take of subject(s) {', '.join(args.subjects)}, found by trying 01, 02, … "
                "until the server has no more)"
            )
        return 0
    if not args.quiet:
        print(f"{source.title}\n  licence: {source.licence}\n  credit:  {source.credit}", file=sys.stderr)
        if source.note:
            print(f"  note:    {source.note}", file=sys.stderr)
        print(f"  cache:   {dest}", file=sys.stderr)
    progress, close = tqdm_progress("download", quiet=args.quiet)
    options = dict(
        base_url=args.url,
        retries=args.retries,
        timeout=args.timeout,
        update_registry=args.update_registry,
        progress=progress,
        raise_on_error=False,
    )
    try:
        results = dl.fetch_files(files, dest, **options) if files else []
        if args.source == "cmu" and args.subjects:
            results += dl.fetch_cmu_subjects(args.subjects, dest, **options)
    finally:
        close()
    failed = [r for r in results if r.status == "failed"]
    if not args.quiet:
        for r in results:
            if r.status == "failed":
                continue
            how = "SHA-256" if r.verified == "sha256" else "size + parse (no published checksum)"
            print(f"{r.status:10s} {r.file.relpath}  [{how}]", file=sys.stderr)
        unpinned = [r for r in results if r.status != "failed" and r.verified != "sha256"]
        if unpinned and not args.update_registry:
            print(
                f"note: {len(unpinned)} file(s) were checked by size and parsing only; run again with "
                "--update-registry to pin their SHA-256",
                file=sys.stderr,
            )
    if args.update_registry:
        pinned = {r.file.relpath: [r.sha256, r.size] for r in results if r.status != "failed"}
        print(json.dumps(pinned, indent=1, sort_keys=True))
    for r in failed:
        print(f"sparsemocap download: failed: {r.error}", file=sys.stderr)
    if failed:
        print(
            f"sparsemocap download: {len(failed)} of {len(results)} file(s) failed; nothing of them "
            "was kept. Run the same command again to retry.",
            file=sys.stderr,
        )
        return 1
    if not args.quiet:
        print(f"{len(results)} file(s) ready in {dest}", file=sys.stderr)
    return 0
