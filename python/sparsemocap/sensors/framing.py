"""Resynchronising decoding of binary packet streams that start with a fixed header.

:class:`FramedDecoder` holds the one loop every binary protocol here needs:
find the header, ask the protocol how long the packet is and whether its
checksum holds, decode it, and on failure slide one byte and search again.
Bytes of a packet torn across reads stay buffered until the rest arrives.

Counting rules (the same for every protocol):

* ``checksum_errors`` -- a complete packet with a plausible header failed its
  checksum *while the stream was in sync* (right after a good packet, or at
  the start).  Header bytes found while hunting through garbage that then fail
  the checksum are not counted: they are garbage, not damaged packets.
* ``resyncs`` -- a good packet was found after bytes had to be skipped.
* ``bytes_discarded`` -- every byte that was not part of a good packet.

A header whose packet is still incomplete waits for more bytes, unless a
complete good packet already follows it in the buffer: then it was a false
header in garbage (say, an Xbus length byte announcing 2 kB), and waiting for
it would hold back good packets.
"""

from __future__ import annotations

from .base import Decoder, Sample

__all__ = ["FramedDecoder", "NEED_MORE", "NOT_A_PACKET", "BAD_CHECKSUM"]

#: :meth:`FramedDecoder._frame` results other than a packet length.
NEED_MORE = 0
NOT_A_PACKET = -1
BAD_CHECKSUM = -2


class FramedDecoder(Decoder):
    """A :class:`Decoder` for ``header … checksum`` packets (subclasses set ``header``)."""

    header: bytes = b""

    def __init__(self, device: str = "sensor") -> None:
        super().__init__(device)
        self._synced = True
        self._skipped = 0

    def _frame(self, buf: bytearray, start: int) -> int:  # pragma: no cover - abstract
        """Length of the good packet at ``start``, or NEED_MORE / NOT_A_PACKET / BAD_CHECKSUM."""
        raise NotImplementedError

    def _decode(self, buf: bytearray, start: int, length: int, host_time: float, out: list[Sample]) -> None:
        raise NotImplementedError  # pragma: no cover - abstract

    def _good_packet_after(self, buf: bytearray, start: int) -> bool:
        """Whether a complete packet with a good checksum starts after ``start``."""
        k = buf.find(self.header, start + 1)
        while k >= 0:
            if self._frame(buf, k) > 0:
                return True
            k = buf.find(self.header, k + 1)
        return False

    def _skip(self, n: int) -> None:
        if n > 0:
            self._skipped += n
            self.stats.bytes_discarded += n
            self._synced = False

    def feed(self, data: bytes, host_time: float) -> list[Sample]:
        buf = self._buf
        buf += data
        out: list[Sample] = []
        header = self.header
        pos = 0
        while True:
            j = buf.find(header, pos)
            if j < 0:
                # a header may be split across reads: keep its possible first bytes
                keep = max(pos, len(buf) - (len(header) - 1))
                if len(header) > 1 and keep < len(buf) and not header.startswith(bytes(buf[keep:])):
                    keep = len(buf)
                self._skip(keep - pos)
                pos = keep
                break
            self._skip(j - pos)
            pos = j
            length = self._frame(buf, j)
            if length == NEED_MORE:
                if not self._good_packet_after(buf, j):
                    break
                length = NOT_A_PACKET  # a false header in garbage must not hold back good packets
            if length > 0:
                if self._skipped:
                    self.stats.resyncs += 1
                    self._skipped = 0
                self.stats.packets += 1
                self._synced = True
                self._decode(buf, j, length, host_time, out)
                pos = j + length
                continue
            if length == BAD_CHECKSUM and self._synced:
                self.stats.checksum_errors += 1
            self._skip(1)
            pos += 1
        del buf[:pos]
        return out
