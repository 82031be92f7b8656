"""UDP output of reconstructed poses, for game engines and DCC tools.

Two datagram kinds (``docs/network.md`` is the specification), all
little-endian:

* **skeleton** (kind 1), sent first and then periodically: the joint names,
  parents and rest offsets, so a receiver that starts late can build its
  armature;
* **frame** (kind 2), one per reconstructed frame: frame counter, timestamp,
  the skeleton's id, then per joint its local rotation (4 × float32, x-first)
  and the root translation.

Both start with the same 8-byte header ``magic "SMCP", version u16, kind u8,
flags u8``.  :class:`UdpSender` sends; :func:`decode` and
:class:`UdpReceiver` read them back in pure Python (the Blender receiver in
``examples/blender/`` carries its own copy of the decoder, since Blender's
Python has no sparsemocap).
"""

from __future__ import annotations

import math
import socket
import struct
import time
import zlib
from dataclasses import dataclass

import numpy as np

from .errors import SparsemocapError
from .skeleton import Skeleton

__all__ = [
    "MAGIC",
    "VERSION",
    "KIND_SKELETON",
    "KIND_FRAME",
    "MAX_DATAGRAM",
    "NetworkFormatError",
    "SkeletonMessage",
    "FrameMessage",
    "encode_skeleton",
    "encode_frame",
    "decode",
    "parse_address",
    "UdpSender",
    "UdpReceiver",
]

MAGIC = b"SMCP"
VERSION = 1
KIND_SKELETON = 1
KIND_FRAME = 2
#: largest UDP payload over IPv4
MAX_DATAGRAM = 65507

_HEADER = struct.Struct("<4sHBB")  # magic, version, kind, flags
_SKELETON_HEAD = struct.Struct("<IHHf")  # skeleton id, joints, reserved, fps
_JOINT = struct.Struct("<h3fB")  # parent, offset xyz (m), is_end
_FRAME_HEAD = struct.Struct("<IdIHH")  # counter, timestamp, skeleton id, joints, reserved


class NetworkFormatError(SparsemocapError, ValueError):
    """A datagram that is not a valid sparsemocap message."""


@dataclass
class SkeletonMessage:
    """The skeleton description: what a receiver needs to build its armature.

    Attributes:
        skeleton_id: CRC-32 of the joint table; frames name it.
        names: joint names.
        parents: ``[J]`` parent index, −1 for the root.
        offsets: ``[J, 3]`` rest offsets from the parent, parent frame, metres
            (world Y-up; at rest every joint frame is world-aligned).
        is_end: ``[J]`` end nodes (carry no rotation of their own).
        fps: nominal frame rate of the stream.
    """

    skeleton_id: int
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    is_end: np.ndarray
    fps: float


@dataclass
class FrameMessage:
    """One pose.

    Attributes:
        counter: frame counter (u32, wraps), consecutive from the sender.
        timestamp: sender time of the frame, seconds.
        skeleton_id: id of the :class:`SkeletonMessage` it belongs to.
        rotations: ``[J, 4]`` float32 local rotations, x-first.
        root_translation: ``[3]`` float32 root position, metres, world Y-up.
    """

    counter: int
    timestamp: float
    skeleton_id: int
    rotations: np.ndarray
    root_translation: np.ndarray


def _joint_table(skeleton: Skeleton) -> bytes:
    out = bytearray()
    for name, parent, offset, end in zip(skeleton.names, skeleton.parents, skeleton.offsets, skeleton.is_end):
        raw = name.encode("utf-8")
        if len(raw) > 255:
            raise NetworkFormatError(f"joint name {name[:40]!r}… is longer than 255 bytes")
        out += bytes([len(raw)]) + raw + _JOINT.pack(int(parent), *map(float, offset), int(bool(end)))
    return bytes(out)


def skeleton_id(skeleton: Skeleton) -> int:
    """The CRC-32 of the skeleton's joint table (names, parents, offsets)."""
    return zlib.crc32(_joint_table(skeleton))


def encode_skeleton(skeleton: Skeleton, fps: float) -> bytes:
    """The skeleton datagram of ``skeleton``."""
    table = _joint_table(skeleton)
    head = _SKELETON_HEAD.pack(zlib.crc32(table), skeleton.n_nodes, 0, float(fps))
    data = _HEADER.pack(MAGIC, VERSION, KIND_SKELETON, 0) + head + table
    if len(data) > MAX_DATAGRAM:
        raise NetworkFormatError(f"skeleton message of {len(data)} bytes exceeds a UDP datagram")
    return data


def encode_frame(
    counter: int, timestamp: float, skel_id: int, rotations: np.ndarray, root_translation: np.ndarray
) -> bytes:
    """The frame datagram (rotations ``[J, 4]`` x-first, root ``[3]`` metres)."""
    rot = np.ascontiguousarray(rotations, dtype="<f4")
    if rot.ndim != 2 or rot.shape[1] != 4:
        raise NetworkFormatError(f"rotations must be [J, 4], got {rot.shape}")
    root = np.ascontiguousarray(root_translation, dtype="<f4").reshape(3)
    head = _FRAME_HEAD.pack(int(counter) & 0xFFFFFFFF, float(timestamp), int(skel_id), rot.shape[0], 0)
    return _HEADER.pack(MAGIC, VERSION, KIND_FRAME, 0) + head + rot.tobytes() + root.tobytes()


def decode(data: bytes) -> SkeletonMessage | FrameMessage:
    """Decode one datagram; :class:`NetworkFormatError` saying what is wrong."""
    if len(data) < _HEADER.size:
        raise NetworkFormatError(f"datagram of {len(data)} bytes is shorter than the header")
    magic, version, kind, _flags = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise NetworkFormatError(f"bad magic {magic!r} (expected {MAGIC!r})")
    if version != VERSION:
        raise NetworkFormatError(f"protocol version {version}, this decoder reads {VERSION}")
    if kind == KIND_FRAME:
        return _decode_frame(data)
    if kind == KIND_SKELETON:
        return _decode_skeleton(data)
    raise NetworkFormatError(f"unknown message kind {kind}")


def _decode_frame(data: bytes) -> FrameMessage:
    pos = _HEADER.size
    if len(data) < pos + _FRAME_HEAD.size:
        raise NetworkFormatError("frame datagram truncated in its header")
    counter, stamp, sid, n, _ = _FRAME_HEAD.unpack_from(data, pos)
    pos += _FRAME_HEAD.size
    need = pos + 16 * n + 12
    if len(data) != need:
        raise NetworkFormatError(f"frame datagram of {len(data)} bytes, {need} expected for {n} joints")
    rot = np.frombuffer(data, dtype="<f4", count=4 * n, offset=pos).reshape(n, 4)
    root = np.frombuffer(data, dtype="<f4", count=3, offset=pos + 16 * n)
    return FrameMessage(counter, stamp, sid, rot.copy(), root.copy())


def _decode_skeleton(data: bytes) -> SkeletonMessage:
    pos = _HEADER.size
    if len(data) < pos + _SKELETON_HEAD.size:
        raise NetworkFormatError("skeleton datagram truncated in its header")
    sid, n, _, fps = _SKELETON_HEAD.unpack_from(data, pos)
    pos += _SKELETON_HEAD.size
    table_start = pos
    names, parents, offsets, ends = [], [], [], []
    for j in range(n):
        if pos >= len(data):
            raise NetworkFormatError(f"skeleton datagram truncated at joint {j} of {n}")
        length = data[pos]
        name_end = pos + 1 + length
        if name_end + _JOINT.size > len(data):
            raise NetworkFormatError(f"skeleton datagram truncated at joint {j} of {n}")
        try:
            names.append(data[pos + 1 : name_end].decode("utf-8"))
        except UnicodeDecodeError:
            raise NetworkFormatError(f"joint {j}: name is not UTF-8") from None
        parent, x, y, z, end = _JOINT.unpack_from(data, name_end)
        if not (parent == -1 if j == 0 else 0 <= parent < j):
            raise NetworkFormatError(f"joint {j} ({names[-1]!r}): parent {parent} is not an earlier joint")
        parents.append(parent)
        offsets.append((x, y, z))
        ends.append(bool(end))
        pos = name_end + _JOINT.size
    if pos != len(data):
        raise NetworkFormatError(f"skeleton datagram has {len(data) - pos} bytes after its {n} joints")
    if zlib.crc32(data[table_start:pos]) != sid:
        raise NetworkFormatError("skeleton datagram: the id is not the CRC-32 of its joint table")
    return SkeletonMessage(
        sid,
        tuple(names),
        np.array(parents, dtype=np.int64),
        np.array(offsets, dtype=np.float64).reshape(n, 3),
        np.array(ends, dtype=bool),
        float(fps),
    )


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"HOST:PORT"`` or ``"PORT"`` → ``(host, port)``; :class:`SparsemocapError` if malformed."""
    host, _, port = str(text).rpartition(":")
    host = host.strip("[]") or default_host
    try:
        number = int(port)
    except ValueError:
        raise SparsemocapError(f"UDP address {text!r}: expected HOST:PORT") from None
    if not 0 < number < 65536:
        raise SparsemocapError(f"UDP address {text!r}: port must be in 1…65535")
    return host, number


class UdpSender:
    """Sends the skeleton and one frame datagram per pose to ``(host, port)``.

    The skeleton goes out before the first frame and then every
    ``skeleton_interval`` seconds.  Sending never blocks; a datagram the OS
    refuses (no route, buffer full) is counted in ``errors`` and dropped —
    a live stream must not stall on a missing receiver.
    """

    def __init__(self, host: str, port: int, skeleton: Skeleton, fps: float, skeleton_interval: float = 1.0):
        self.address = (host, int(port))
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._skeleton = encode_skeleton(skeleton, fps)
        self.skeleton_id = skeleton_id(skeleton)
        self.n_joints = skeleton.n_nodes
        self.skeleton_interval = float(skeleton_interval)
        self._last_skeleton = -math.inf
        self.counter = 0
        self.sent = 0
        self.errors = 0

    def _send(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.address)
            self.sent += 1
        except OSError:
            self.errors += 1

    def send_skeleton(self) -> None:
        self._send(self._skeleton)
        self._last_skeleton = time.monotonic()

    def send_frame(
        self, rotations: np.ndarray, root_translation: np.ndarray, timestamp: float | None = None
    ) -> None:
        """Send one pose (``[J, 4]`` x-first local rotations, root ``[3]`` m)."""
        if np.shape(rotations)[0] != self.n_joints:
            raise NetworkFormatError(
                f"{np.shape(rotations)[0]} rotations for a {self.n_joints}-joint skeleton"
            )
        if time.monotonic() - self._last_skeleton >= self.skeleton_interval:
            self.send_skeleton()
        stamp = time.time() if timestamp is None else timestamp
        self._send(encode_frame(self.counter, stamp, self.skeleton_id, rotations, root_translation))
        self.counter = (self.counter + 1) & 0xFFFFFFFF

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpSender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpReceiver:
    """Receives and decodes datagrams on ``(host, port)`` (port 0: any free port,
    see :attr:`port`); invalid datagrams are counted in ``invalid`` and skipped."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.bind((host, int(port)))
        self.port = self._sock.getsockname()[1]
        self.invalid = 0

    def receive(self, timeout: float) -> SkeletonMessage | FrameMessage | None:
        """The next valid message, or None when none arrives within ``timeout`` s."""
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            self._sock.settimeout(max(0.0, deadline - time.monotonic()) or 1e-6)
            try:
                data = self._sock.recv(MAX_DATAGRAM)
            except (socket.timeout, BlockingIOError):
                return None
            try:
                return decode(data)
            except NetworkFormatError:
                self.invalid += 1
                if time.monotonic() >= deadline:
                    return None

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> UdpReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
