"""Fetching a live-view page from a command that runs in a worker thread."""

from __future__ import annotations

import threading
import time
import urllib.request


def fetch_while_running(worker: threading.Thread, port: int, wait: float = 20.0) -> bytes:
    """The page at ``http://127.0.0.1:PORT/``, polled while ``worker`` runs
    (``b""`` if it never answered within ``wait`` seconds); then joins the worker."""
    page = b""
    deadline = time.monotonic() + wait
    while time.monotonic() < deadline and worker.is_alive() and not page:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as response:
                page = response.read()
        except OSError:
            time.sleep(0.1)
    worker.join(timeout=60)
    return page
