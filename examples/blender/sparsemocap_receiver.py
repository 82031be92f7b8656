"""Animate a Blender armature live from a sparsemocap UDP pose stream.

Run inside Blender (tested with Blender 3.4)::

    # interactive: the armature follows the stream until Blender quits
    blender --python sparsemocap_receiver.py -- --port 9763

    # headless: receive N frames, optionally keyframe them and save
    blender -b --factory-startup --python sparsemocap_receiver.py -- \
        --port 9763 --frames 300 --record --save out.blend --report pose.json

and send with ``sparsemocap stream ... --udp 127.0.0.1:9763``.  The protocol
is specified in ``docs/network.md``; this file carries its own decoder
(Blender's Python does not have the sparsemocap package).

The armature is built from the first skeleton message: one bone per joint
that has a child, from the joint to its first child (end nodes are bone
tails), in Blender's Z-up world (a Y-up vector ``(x, y, z)`` becomes
``(x, -z, y)``).  Each frame sets every pose bone's quaternion to the joint's
local rotation expressed in the bone's rest frame, and the root bone's
location to the root translation.
"""

from __future__ import annotations

import argparse
import json
import socket
import struct
import sys
import time
import zlib

import bpy
from mathutils import Quaternion, Vector

MAGIC = b"SMCP"
VERSION = 1
HEADER = struct.Struct("<4sHBB")
SKELETON_HEAD = struct.Struct("<IHHf")
JOINT = struct.Struct("<h3fB")
FRAME_HEAD = struct.Struct("<IdIHH")

# Y-up (sparsemocap) → Z-up (Blender): +90° about X
Y_TO_Z = Quaternion((1.0, 0.0, 0.0), 1.5707963267948966)


# --------------------------------------------------------------------------- decoding


def decode(data: bytes):
    """``("skeleton", dict)``, ``("frame", dict)`` or None for an invalid datagram."""
    if len(data) < HEADER.size:
        return None
    magic, version, kind, _ = HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION:
        return None
    pos = HEADER.size
    try:
        if kind == 2:
            counter, stamp, sid, n, _ = FRAME_HEAD.unpack_from(data, pos)
            pos += FRAME_HEAD.size
            if len(data) != pos + 16 * n + 12:
                return None
            vals = struct.unpack_from(f"<{4 * n + 3}f", data, pos)
            rots = [vals[4 * j : 4 * j + 4] for j in range(n)]  # x, y, z, w
            return "frame", {
                "counter": counter,
                "timestamp": stamp,
                "id": sid,
                "rotations": rots,
                "root": vals[4 * n :],
            }
        if kind == 1:
            sid, n, _, fps = SKELETON_HEAD.unpack_from(data, pos)
            pos += SKELETON_HEAD.size
            start = pos
            joints = []
            for _j in range(n):
                length = data[pos]
                name = data[pos + 1 : pos + 1 + length].decode("utf-8")
                parent, x, y, z, end = JOINT.unpack_from(data, pos + 1 + length)
                joints.append({"name": name, "parent": parent, "offset": (x, y, z), "end": bool(end)})
                pos += 1 + length + JOINT.size
            if pos != len(data) or zlib.crc32(data[start:pos]) != sid:
                return None
            return "skeleton", {"id": sid, "fps": fps, "joints": joints}
    except (struct.error, IndexError, UnicodeDecodeError):
        return None
    return None


def to_z_up(v) -> Vector:
    return Vector((v[0], -v[2], v[1]))


def rot_to_z_up(q_xyzw) -> Quaternion:
    x, y, z, w = q_xyzw
    return Y_TO_Z @ Quaternion((w, x, y, z)) @ Y_TO_Z.inverted()


# --------------------------------------------------------------------------- armature


class Rig:
    """The armature built from one skeleton message, and how to pose it."""

    def __init__(self, skeleton: dict, name: str = "sparsemocap") -> None:
        self.id = skeleton["id"]
        self.joints = skeleton["joints"]
        n = len(self.joints)
        children = [[] for _ in range(n)]
        for j, jt in enumerate(self.joints):
            if jt["parent"] >= 0:
                children[jt["parent"]].append(j)
        # rest positions, Y-up, metres (at rest every joint frame is world-aligned)
        rest = [None] * n
        for j, jt in enumerate(self.joints):
            p = jt["parent"]
            off = Vector(jt["offset"])
            rest[j] = off if p < 0 else rest[p] + off
        self.rest = rest
        self.bone_of = {}  # joint index -> bone name, for joints that get a bone
        arm = bpy.data.armatures.new(name)
        obj = bpy.data.objects.new(name, arm)
        bpy.context.scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
        bpy.ops.object.mode_set(mode="EDIT")
        edit = {}
        for j, jt in enumerate(self.joints):
            if jt["end"] and not children[j]:
                continue
            head = to_z_up(rest[j])
            tail = None
            for c in children[j]:
                if (rest[c] - rest[j]).length > 1e-4:
                    tail = to_z_up(rest[c])
                    break
            if tail is None:  # a joint with zero-length children: a short bone upward
                tail = head + Vector((0.0, 0.0, 0.05))
            bone = arm.edit_bones.new(jt["name"])
            bone.head, bone.tail, bone.roll = head, tail, 0.0
            p = jt["parent"]
            while p >= 0 and p not in edit:
                p = self.joints[p]["parent"]
            if p >= 0:
                bone.parent = edit[p]
            edit[j] = bone
            self.bone_of[j] = bone.name
        bpy.ops.object.mode_set(mode="OBJECT")
        self.obj = obj
        # rest orientation of each bone in armature space, and its inverse
        self.rest_rot = {j: arm.bones[b].matrix_local.to_quaternion() for j, b in self.bone_of.items()}
        for b in obj.pose.bones:
            b.rotation_mode = "QUATERNION"
        self.root_index = 0

    def apply(self, frame: dict) -> None:
        """Pose the armature: ``basis_j = B_j⁻¹ · q'_j · B_j`` (``q'`` the local
        rotation in Z-up, ``B_j`` the bone's rest orientation), so that the
        bone's armature-space orientation is ``G'_j · B_j``."""
        rots = frame["rotations"]
        # a bone's parent may be a joint without a bone only for end nodes, which
        # have no children: every bone's chain of local rotations is complete
        for j, name in self.bone_of.items():
            q = rot_to_z_up(rots[j])
            b = self.rest_rot[j]
            self.obj.pose.bones[name].rotation_quaternion = b.inverted() @ q @ b
        root = self.bone_of.get(0)
        if root is not None:
            delta = to_z_up(frame["root"]) - to_z_up(self.rest[0])
            self.obj.pose.bones[root].location = self.rest_rot[0].inverted() @ delta

    def keyframe(self, frame_number: int) -> None:
        for name in self.bone_of.values():
            pb = self.obj.pose.bones[name]
            pb.keyframe_insert("rotation_quaternion", frame=frame_number)
            if name == self.bone_of.get(0):
                pb.keyframe_insert("location", frame=frame_number)

    def report(self) -> dict:
        """Blender's evaluated pose, back in sparsemocap terms (Y-up): per bone
        the global rotation ``G_j`` (x-first) and the head position."""
        bpy.context.view_layer.update()
        out = {}
        inv = Y_TO_Z.inverted()
        for j, name in self.bone_of.items():
            pb = self.obj.pose.bones[name]
            m = self.obj.matrix_world @ pb.matrix
            g = inv @ m.to_quaternion() @ self.rest_rot[j].inverted() @ Y_TO_Z
            head = m.translation
            out[self.joints[j]["name"]] = {
                "global_rotation": [g.x, g.y, g.z, g.w],
                "head": [head.x, head.z, -head.y],
            }
        return out


# --------------------------------------------------------------------------- main


def parse_args(argv):
    p = argparse.ArgumentParser(prog="sparsemocap_receiver.py", description=__doc__.split("\n")[0])
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=9763, help="UDP port (default 9763)")
    p.add_argument("--frames", type=int, default=0, help="stop after N frames (0: run until quit)")
    p.add_argument("--timeout", type=float, default=10.0, help="headless: give up after S s without data")
    p.add_argument("--record", action="store_true", help="insert a keyframe per received frame")
    p.add_argument("--save", help="headless: save the .blend file at the end")
    p.add_argument("--report", help="write the received and applied pose of the last frame to this JSON")
    p.add_argument("--ready", help="headless: create this file once the socket listens")
    return p.parse_args(argv)


class Receiver:
    def __init__(self, args) -> None:
        self.args = args
        self.sock = socket.socket(socket.AF_INET6 if ":" in args.host else socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((args.host, args.port))
        self.sock.setblocking(False)
        self.rig = None
        self.frames = 0
        self.last = None
        self.dropped = 0
        self.invalid = 0

    def handle(self, data: bytes) -> None:
        msg = decode(data)
        if msg is None:
            self.invalid += 1
            return
        kind, body = msg
        if kind == "skeleton":
            if self.rig is None or self.rig.id != body["id"]:
                self.rig = Rig(body)
                print(f"sparsemocap receiver: armature of {len(body['joints'])} joints", file=sys.stderr)
            return
        if self.rig is None or body["id"] != self.rig.id or len(body["rotations"]) != len(self.rig.joints):
            return  # wait for the skeleton this frame belongs to
        if self.last is not None:
            self.dropped += max(0, (body["counter"] - self.last["counter"] - 1) & 0xFFFFFFFF)
        self.rig.apply(body)
        self.frames += 1
        if self.args.record:
            self.rig.keyframe(self.frames)
            bpy.context.scene.frame_end = self.frames
        self.last = body

    def poll(self) -> int:
        """Handle every datagram waiting; the number handled."""
        n = 0
        while True:
            try:
                data = self.sock.recv(65507)
            except (BlockingIOError, InterruptedError):
                return n
            self.handle(data)
            n += 1

    def done(self) -> bool:
        return bool(self.args.frames) and self.frames >= self.args.frames

    def finish(self) -> None:
        if self.args.report:
            report = {
                "frames": self.frames,
                "dropped": self.dropped,
                "invalid": self.invalid,
                "last": None,
            }
            if self.last is not None:
                report["last"] = {
                    "counter": self.last["counter"],
                    "timestamp": self.last["timestamp"],
                    "rotations": [list(q) for q in self.last["rotations"]],
                    "root": list(self.last["root"]),
                    "applied": self.rig.report(),
                }
            with open(self.args.report, "w", encoding="utf-8") as fh:
                json.dump(report, fh)
        if self.args.save:
            bpy.ops.wm.save_as_mainfile(filepath=self.args.save)
        self.sock.close()


def run_headless(rx: Receiver) -> None:
    if rx.args.ready:
        open(rx.args.ready, "w").close()
    last_data = time.monotonic()
    while not rx.done():
        if rx.poll():
            last_data = time.monotonic()
        elif time.monotonic() - last_data > rx.args.timeout:
            print(f"sparsemocap receiver: no data for {rx.args.timeout:g} s, stopping", file=sys.stderr)
            break
        else:
            time.sleep(0.002)
    rx.finish()


def run_live(rx: Receiver) -> None:
    def tick():
        rx.poll()
        if rx.done():
            rx.finish()
            return None
        return 1.0 / 120.0

    bpy.app.timers.register(tick)


def main() -> None:
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    rx = Receiver(parse_args(argv))
    print(f"sparsemocap receiver: listening on {rx.args.host}:{rx.args.port}", file=sys.stderr)
    if bpy.app.background:
        run_headless(rx)
    else:
        run_live(rx)


if __name__ == "__main__":
    main()
