"""The bench's SocketCAN reader: every frame, and a count of the frames the kernel dropped.

A CAN_RAW socket queues received frames in the kernel until its reader takes them; when the
queue (the socket's receive buffer, ``SO_RCVBUF``) is full the kernel drops the newest frame
and counts it. python-can's ``SocketcanBus`` neither asks for that count nor could parse it
(it accepts exactly one ancillary record, the timestamp), so the bench reads its channel with
this small reader instead:

- ``SO_RXQ_OVFL``: every received frame carries the socket's drop counter (a 32-bit count of
  frames dropped since the socket was opened) as ancillary data; ``SO_MEMINFO`` reads the same
  counter at the end, which also covers drops after the last frame read;
- ``SO_RCVBUF`` (``SO_RCVBUFFORCE`` as root, past ``net.core.rmem_max``) enlarged, so a reader
  that falls behind for a while loses nothing;
- many frames per system call: when its queue here is empty, ``recv`` waits (``select``) and
  then takes every frame the kernel holds in one ``recvmmsg`` (``dbc.socketcan_io``), so a busy
  bus costs two system calls per wake-up instead of two per frame (each costs tens of
  microseconds inside a user-mode Linux guest); ``buffered`` says how many frames it holds;
- read in the caller's thread. A reader thread would not drain faster under CPython's GIL: a
  thread that wakes for each frame waits up to the switch interval (5 ms) for a busy main
  thread, slower than the main thread reading the socket itself; the large receive buffer is
  what absorbs a recorder that falls behind.

Frames come out as ``can.Message`` with the kernel's receive timestamp (``SO_TIMESTAMPNS``),
exactly as python-can's SocketCAN interface builds them.
"""

from __future__ import annotations

import select
import socket
import struct
from collections import deque

import can

from dbc.socketcan_io import BatchReceiver

CAN_RAW = 1
SOL_CAN_RAW = 101
CAN_RAW_FD_FRAMES = 5
CAN_RAW_ERR_FILTER, CAN_ERR_MASK = 2, 0x1FFFFFFF  # every error class, as python-can's SocketcanBus receives them
SO_TIMESTAMPNS = 35
SO_RXQ_OVFL = 40
SO_RCVBUFFORCE = 33
SO_MEMINFO = 55
SK_MEMINFO_DROPS = 8
CAN_MTU, CANFD_MTU = 16, 72
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
CANFD_BRS, CANFD_ESI = 0x01, 0x02
_HEADER = struct.Struct("=IBB2x")
_TIMESPEC = struct.Struct("@ll")
_U32 = struct.Struct("=I")
_ANCILLARY_BYTES = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_U32.size)

# 8 MiB: at the kernel's ~1 KiB accounting per CAN frame, several thousand frames, i.e. seconds
# of the bench's busiest bus (a few thousand frames/s at the fastest pacing the tier uses)
DEFAULT_RCVBUF_BYTES = 8 << 20


def _message(cf: bytes, ancillary, msg_flags: int, channel: str) -> tuple[can.Message, int | None]:
    can_id, length, flags = _HEADER.unpack_from(cf)
    ts = 0.0
    drops = None
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = _TIMESPEC.unpack_from(data)
            ts = sec + nsec * 1e-9
        elif level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(data) >= 4:
            drops = _U32.unpack_from(data)[0]
    ext = bool(can_id & CAN_EFF_FLAG)
    is_fd = len(cf) == CANFD_MTU
    msg = can.Message(timestamp=ts, channel=channel, arbitration_id=can_id & (0x1FFFFFFF if ext else 0x7FF),
                      is_extended_id=ext, is_remote_frame=bool(can_id & CAN_RTR_FLAG),
                      is_error_frame=bool(can_id & CAN_ERR_FLAG), is_fd=is_fd,
                      is_rx=not bool(msg_flags & socket.MSG_DONTROUTE), bitrate_switch=bool(flags & CANFD_BRS),
                      error_state_indicator=bool(flags & CANFD_ESI), dlc=length, data=cf[8:8 + length])
    return msg, drops


class DropCountingReader:
    """Receive-only SocketCAN channel with kernel drop counting (see the module docstring).

    ``recv(timeout)`` as python-can's; ``rx_dropped_frames``: frames the kernel dropped on this
    socket so far (0 when none; ``None`` if the kernel does not report it); ``rcvbuf_bytes``:
    the receive buffer the kernel granted.
    """

    def __init__(self, channel: str, *, fd: bool = False, rcvbuf_bytes: int | None = DEFAULT_RCVBUF_BYTES):
        self.channel = channel
        self.channel_info = f"SocketCAN (drop-counting reader): {channel}"
        self._sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, CAN_RAW)
        try:
            if fd:
                self._sock.setsockopt(SOL_CAN_RAW, CAN_RAW_FD_FRAMES, 1)
            self._sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            # error frames too (recorded and counted as in process, never decoded)
            self._sock.setsockopt(SOL_CAN_RAW, CAN_RAW_ERR_FILTER, struct.pack("=I", CAN_ERR_MASK))
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
                self._ovfl = True
            except OSError:
                self._ovfl = False
            if rcvbuf_bytes:
                try:  # root (CAP_NET_ADMIN): past net.core.rmem_max
                    self._sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, int(rcvbuf_bytes))
                except OSError:
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf_bytes))
            self.rcvbuf_bytes = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
            self._sock.bind((channel,))
        except BaseException:
            self._sock.close()
            raise
        self._drops_seen = 0
        self._closed = False
        try:
            self._batch: BatchReceiver | None = BatchReceiver(self._sock, channel)
        except OSError:  # no recvmmsg here: one recvmsg per frame
            self._batch = None
        self._queue: deque[can.Message] = deque()

    @property
    def buffered(self) -> int:
        """Frames already taken from the kernel and not yet returned by :meth:`recv`."""
        return len(self._queue)

    # -- reading ---------------------------------------------------------------------------

    def _read_one(self) -> can.Message:
        try:
            cf, anc, flags, _addr = self._sock.recvmsg(CANFD_MTU, _ANCILLARY_BYTES)
        except OSError as err:
            raise can.CanOperationError(f"receiving on {self.channel}: {err.strerror or err}") from err
        msg, drops = _message(cf, anc, flags, self.channel)
        if drops is not None:
            self._drops_seen = drops
        return msg

    def _read_batch(self) -> None:
        try:
            got = self._batch.read()
        except OSError as err:
            raise can.CanOperationError(f"receiving on {self.channel}: {err.strerror or err}") from err
        for msg, drops in got:
            if drops is not None:
                self._drops_seen = drops
            self._queue.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._queue:
            return self._queue.popleft()
        try:
            ready, _, _ = select.select([self._sock], [], [], timeout)
        except (OSError, ValueError) as err:  # the interface went away, or the socket was closed
            raise can.CanOperationError(f"receiving on {self.channel}: {err}") from err
        if not ready:
            return None
        if self._batch is None:
            return self._read_one()
        self._read_batch()
        return self._queue.popleft() if self._queue else None

    @property
    def rx_dropped_frames(self) -> int | None:
        """Frames dropped by the kernel on this socket since it was opened (None: cannot tell)."""
        final = None
        if not self._closed:
            try:
                info = self._sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * (SK_MEMINFO_DROPS + 1))
                final = _U32.unpack_from(info, 4 * SK_MEMINFO_DROPS)[0]
            except OSError:
                final = None
        if final is None and not self._ovfl:
            return None
        self._drops_seen = max(self._drops_seen, final or 0)
        return self._drops_seen

    def shutdown(self) -> None:
        if self._closed:
            return
        self.rx_dropped_frames  # the final count, while the socket is open
        self._closed = True
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.shutdown()
