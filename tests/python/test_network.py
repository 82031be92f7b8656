"""UDP pose stream: datagram layout, decoder errors, sender → receiver on 127.0.0.1."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sparsemocap.errors import SparsemocapError
from sparsemocap.network import (
    KIND_FRAME,
    MAGIC,
    FrameMessage,
    NetworkFormatError,
    SkeletonMessage,
    UdpReceiver,
    UdpSender,
    decode,
    encode_frame,
    encode_skeleton,
    parse_address,
    skeleton_id,
)
from sparsemocap.skeleton import Skeleton


def _skeleton() -> Skeleton:
    names = ("root", "spine", "head", "head_end", "lleg", "lleg_end")
    parents = [-1, 0, 1, 2, 0, 4]
    offsets = [[0, 0, 0], [0, 0.3, 0], [0, 0.25, 0.01], [0, 0.2, 0], [0.1, -0.1, 0], [0, -0.8, 0]]
    return Skeleton(
        names, np.array(parents), np.array(offsets, float), ("ZXY",) * 6, np.array([0, 0, 0, 1, 0, 1], bool)
    )


def test_frame_layout_is_little_endian_and_documented() -> None:
    rot = Rotation.random(6, random_state=0).as_quat()
    data = encode_frame(7, 12.5, 0xDEADBEEF, rot, [1.0, 2.0, 3.0])
    assert data[:4] == MAGIC
    assert struct.unpack_from("<HBB", data, 4) == (1, KIND_FRAME, 0)
    counter, stamp, sid, n, _ = struct.unpack_from("<IdIHH", data, 8)
    assert (counter, stamp, sid, n) == (7, 12.5, 0xDEADBEEF, 6)
    assert len(data) == 8 + 20 + 16 * 6 + 12
    first = struct.unpack_from("<4f", data, 28)
    np.testing.assert_allclose(first, rot[0], rtol=1e-6)  # x-first
    assert struct.unpack_from("<3f", data, 28 + 96) == (1.0, 2.0, 3.0)
    msg = decode(data)
    assert isinstance(msg, FrameMessage)
    np.testing.assert_allclose(msg.rotations, rot, rtol=1e-6)


def test_skeleton_roundtrip() -> None:
    sk = _skeleton()
    msg = decode(encode_skeleton(sk, 30.0))
    assert isinstance(msg, SkeletonMessage)
    assert msg.names == sk.names and msg.fps == 30.0
    np.testing.assert_array_equal(msg.parents, sk.parents)
    np.testing.assert_allclose(msg.offsets, sk.offsets, atol=1e-7)
    np.testing.assert_array_equal(msg.is_end, sk.is_end)
    assert msg.skeleton_id == skeleton_id(sk)


def test_decoder_rejects_bad_datagrams_and_every_truncation() -> None:
    sk = _skeleton()
    good_skel = encode_skeleton(sk, 30.0)
    good_frame = encode_frame(1, 0.0, 5, np.tile([0, 0, 0, 1.0], (6, 1)), np.zeros(3))
    for data in (good_skel, good_frame):
        for cut in range(len(data)):
            with pytest.raises(NetworkFormatError):
                decode(data[:cut])
        with pytest.raises(NetworkFormatError):
            decode(data + b"\0")
    with pytest.raises(NetworkFormatError, match="magic"):
        decode(b"XXXX" + good_frame[4:])
    with pytest.raises(NetworkFormatError, match="version"):
        decode(good_frame[:4] + struct.pack("<H", 9) + good_frame[6:])
    with pytest.raises(NetworkFormatError, match="kind"):
        decode(good_frame[:6] + b"\x07" + good_frame[7:])
    corrupt = bytearray(good_skel)
    corrupt[-5] ^= 0xFF  # an offset byte: the id no longer matches
    with pytest.raises(NetworkFormatError, match="CRC"):
        decode(bytes(corrupt))


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_address("9001") == ("127.0.0.1", 9001)
    for bad in ("host:", "host:x", "host:70000"):
        with pytest.raises(SparsemocapError, match="UDP address"):
            parse_address(bad)


def test_sender_to_receiver_on_localhost() -> None:
    sk = _skeleton()
    rng = np.random.default_rng(0)
    with (
        UdpReceiver("127.0.0.1", 0) as rx,
        UdpSender("127.0.0.1", rx.port, sk, 30.0, skeleton_interval=0.0) as tx,
    ):
        sent = []
        for i in range(20):
            rot = Rotation.random(6, random_state=i).as_quat()
            root = rng.normal(size=3)
            tx.send_frame(rot, root, timestamp=i / 30)
            sent.append((rot, root))
        # garbage on the port is skipped, not fatal
        import socket

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
            junk.sendto(b"not a frame", ("127.0.0.1", rx.port))
        skeletons, frames = 0, []
        while True:
            msg = rx.receive(timeout=0.5)
            if msg is None:
                break
            if isinstance(msg, SkeletonMessage):
                skeletons += 1
                assert msg.names == sk.names
            else:
                frames.append(msg)
        assert skeletons == 20  # interval 0: before every frame
        assert [f.counter for f in frames] == list(range(20))
        assert rx.invalid == 1
        for f, (rot, root) in zip(frames, sent):
            assert f.skeleton_id == tx.skeleton_id
            np.testing.assert_allclose(f.rotations, rot, rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(f.root_translation, root, rtol=1e-6)
        with pytest.raises(NetworkFormatError, match="rotations"):
            tx.send_frame(np.zeros((3, 4)), np.zeros(3))


def test_sender_without_receiver_does_not_block_or_raise() -> None:
    with UdpReceiver() as probe:
        port = probe.port  # a port nobody listens on after this block
    with UdpSender("127.0.0.1", port, _skeleton(), 30.0) as tx:
        for _ in range(50):
            tx.send_frame(np.tile([0, 0, 0, 1.0], (6, 1)), np.zeros(3))
        assert tx.counter == 50
