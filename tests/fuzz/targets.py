"""The Python fuzz targets: one function per reader, ``target(data: bytes) -> None``.

Each writes the bytes to a scratch file and reads it with the package's
reader.  Only the documented refusal may escape (:data:`ALLOWED`, and with
``strict=False`` the :data:`OPEN_FINDINGS` not fixed on this branch yet); any
other exception is a finding.  The targets are plain functions so that the tests
can run them on the seeds and on every regression input without atheris
(``tests/python/test_fuzz_targets.py``); ``fuzz_python.py`` drives them with
atheris.
"""

from __future__ import annotations

import os
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(_HERE.parent / "python"))  # mocap_fixtures: the tiny ASF

from sparsemocap.errors import MocapFormatError, SensorError  # noqa: E402

#: Exceptions each target may raise on bad input (the readers' documentation).
ALLOWED: dict[str, tuple[type[BaseException], ...]] = {
    "asf": (MocapFormatError,),
    "amc": (MocapFormatError,),
    "bvh": (MocapFormatError,),
    "recording": (MocapFormatError, SensorError),
    # The sensor packet decoders resynchronise on garbage and count it; they
    # never raise on any bytes (sparsemocap.sensors.base.Decoder).
    **{name: () for name in ("witmotion", "xsens", "bno08x", "arduino", "dualshock4")},
}

#: Findings whose fix belongs to another part of the project and has not
#: landed on this branch: tolerated by the fuzzers (so they keep searching)
#: and expected failures of the strict regression test
#: (tests/python/test_fuzz_targets.py). Remove an entry when its fix lands.
OPEN_FINDINGS: dict[str, tuple[type[BaseException], ...]] = {
    # (empty) The NPZ finding of the recording reader (issue 13 item 5: zip
    # version 17.3 -> NotImplementedError) was fixed on main and merged.
}

#: Bytes above which an input is cut (keeps each run short; the readers are
#: line based, so longer inputs add little).
MAX_INPUT = 64 * 1024


class _Scratch:
    """One scratch folder per process (tmpfs when there is one)."""

    def __init__(self) -> None:
        base = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
        self.dir = Path(tempfile.mkdtemp(prefix="smc_fuzz_", dir=base))
        self._asf = None

    def write(self, name: str, data: bytes) -> Path:
        path = self.dir / name
        path.write_bytes(data[:MAX_INPUT])
        return path

    def asf(self):
        """The fixed skeleton AMC inputs are read on (the tests' tiny HDM05-like ASF)."""
        if self._asf is None:
            from mocap_fixtures import write_asf

            from sparsemocap.asf_amc import read_asf

            self._asf = read_asf(write_asf(self.dir / "skeleton.asf"))
        return self._asf


_scratch: _Scratch | None = None


def scratch() -> _Scratch:
    global _scratch
    if _scratch is None:
        _scratch = _Scratch()
    return _scratch


def _guard(kind: str, read: Callable[[], object], strict: bool) -> None:
    allowed = ALLOWED[kind] if strict else ALLOWED[kind] + OPEN_FINDINGS.get(kind, ())
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            read()
    except allowed:
        pass


def fuzz_asf(data: bytes, strict: bool = False) -> None:
    from sparsemocap.asf_amc import read_asf

    path = scratch().write("input.asf", data)
    _guard("asf", strict=strict, read=lambda: read_asf(path))


def fuzz_amc(data: bytes, strict: bool = False) -> None:
    from sparsemocap.asf_amc import read_amc

    asf = scratch().asf()
    path = scratch().write("HDM_xx_fuzz_001_120.amc", data)
    _guard("amc", strict=strict, read=lambda: read_amc(path, asf))


def fuzz_bvh(data: bytes, strict: bool = False) -> None:
    from sparsemocap.bvh import read_bvh

    path = scratch().write("input.bvh", data)
    _guard("bvh", strict=strict, read=lambda: read_bvh(path))


def fuzz_recording(data: bytes, strict: bool = False) -> None:
    """The first byte picks the format (even: CSV, odd: NPZ); the rest is the file."""
    from sparsemocap.recording import read_recording

    if not data:
        return
    suffix = ".npz" if data[0] & 1 else ".csv"
    path = scratch().write("input" + suffix, data[1:])
    _guard("recording", strict=strict, read=lambda: read_recording(path))


def _decoder(kind: str):
    from sparsemocap.sensors.arduino import LineDecoder
    from sparsemocap.sensors.bno08x import RvcDecoder
    from sparsemocap.sensors.dualshock4 import Ds4Decoder
    from sparsemocap.sensors.witmotion import WitMotionDecoder
    from sparsemocap.sensors.xsens import XbusDecoder

    classes = {
        "witmotion": WitMotionDecoder,
        "xsens": XbusDecoder,
        "bno08x": RvcDecoder,
        "arduino": LineDecoder,
        "dualshock4": Ds4Decoder,
    }
    return classes[kind]("fuzz")


def _check_sample(kind: str, sample: object) -> None:
    """What a decoder hands out is a well-formed sample, whatever the bytes."""
    import numpy as np

    accel = np.asarray(sample.accel)  # type: ignore[attr-defined]
    if accel.shape != (3,):
        raise AssertionError(f"{kind}: accel of shape {accel.shape}")
    for name, size in (("gyro", 3), ("orientation", 4)):
        value = getattr(sample, name)
        if value is not None and np.asarray(value).shape != (size,):
            raise AssertionError(f"{kind}: {name} of shape {np.asarray(value).shape}")


def fuzz_decoder(kind: str, data: bytes, strict: bool = False) -> None:
    """Feed ``data`` to a fresh decoder of ``kind`` in chunks whose sizes the
    first byte seeds (torn packets at every boundary the fuzzer finds); a
    packetised decoder (USB HID) gets one report per chunk."""
    if not data:
        return
    decoder = _decoder(kind)
    step = 1 + data[0] % (128 if decoder.packetised else 37)
    body = data[1:MAX_INPUT]

    def read() -> None:
        for i in range(0, len(body), step):
            for sample in decoder.feed(body[i : i + step], host_time=i * 1e-3):
                _check_sample(kind, sample)

    _guard(kind, strict=strict, read=read)


TARGETS: dict[str, Callable[[bytes], None]] = {
    **{
        name: (lambda data, strict=False, _n=name: fuzz_decoder(_n, data, strict))
        for name in ("witmotion", "xsens", "bno08x", "arduino", "dualshock4")
    },
    "asf": fuzz_asf,
    "amc": fuzz_amc,
    "bvh": fuzz_bvh,
    "recording": fuzz_recording,
}
