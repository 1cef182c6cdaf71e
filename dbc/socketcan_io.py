"""Batched SocketCAN system calls: many frames per ``recvmmsg``/``sendmmsg`` on a CAN_RAW socket.

python-can's ``SocketcanBus`` makes three or four system calls per frame (``time()``, ``select``,
``recvmsg``/``send``). Natively that is cheap; inside a user-mode Linux guest every system call
is trapped by the host (``ptrace``) and costs 40-130 us, so one frame costs a receiver or a sender
a few hundred microseconds, and the system calls, not the Python work, bound the speed of a
paced run. These helpers take every frame already queued on the socket in one ``recvmmsg`` and
send a sample's frames in one ``sendmmsg``, on the socket python-can opened (its own flags and
filters unchanged: ``MSG_DONTWAIT`` per call, the socket's blocking mode is never touched).

Frames come out exactly as python-can builds them (``dissect_can_frame``, its ``Message``
fields, the kernel's ``SO_TIMESTAMPNS``), in the kernel's order; ``SO_RXQ_OVFL`` counters are
read where the socket asked for them. Where ``recvmmsg``/``sendmmsg`` cannot be had (not
Linux, no libc) :func:`batch_receiver` and :func:`batch_sender` return None and the caller
keeps python-can's own calls.

Used by the DUT shim's bus loop (``dut_shim.runner``), the bench's drop-counting reader
(``bench.run.rx_socketcan``) and the emulator's transmitter. Stdlib, ctypes and python-can only.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import socket
import struct
import sys
from typing import Any, Callable, Sequence

import can

__all__ = ["BATCH_FRAMES", "BatchReceiver", "batch_receiver", "batch_sender", "socketcan_socket"]

BATCH_FRAMES = 64
"""Frames per ``recvmmsg`` at most: more than a tick's budget of the busiest layout (17 classic)
and a few samples' frames, so one call empties what a paced run queues between two wake-ups."""

SO_TIMESTAMPNS = 35
SO_RXQ_OVFL = 40
CANFD_MTU = 72
_CONTROL_BYTES = 64  # CMSG_SPACE(timespec) + CMSG_SPACE(u32) = 32 + 24, rounded up
_CMSG_HDR = struct.Struct("@Nii")  # cmsghdr: size_t cmsg_len; int cmsg_level; int cmsg_type
_TIMESPEC = struct.Struct("@ll")
_U32 = struct.Struct("=I")
_ALIGN = ctypes.sizeof(ctypes.c_size_t)


class _Iovec(ctypes.Structure):
    _fields_ = [("iov_base", ctypes.c_void_p), ("iov_len", ctypes.c_size_t)]


class _Msghdr(ctypes.Structure):
    _fields_ = [("msg_name", ctypes.c_void_p), ("msg_namelen", ctypes.c_uint32),
                ("msg_iov", ctypes.POINTER(_Iovec)), ("msg_iovlen", ctypes.c_size_t),
                ("msg_control", ctypes.c_void_p), ("msg_controllen", ctypes.c_size_t),
                ("msg_flags", ctypes.c_int)]


class _Mmsghdr(ctypes.Structure):
    _fields_ = [("msg_hdr", _Msghdr), ("msg_len", ctypes.c_uint)]


def _libc_calls():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        recvmmsg, sendmmsg = libc.recvmmsg, libc.sendmmsg
    except (OSError, AttributeError):
        return None
    recvmmsg.argtypes = [ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int, ctypes.c_void_p]
    recvmmsg.restype = ctypes.c_int
    sendmmsg.argtypes = [ctypes.c_int, ctypes.POINTER(_Mmsghdr), ctypes.c_uint, ctypes.c_int]
    sendmmsg.restype = ctypes.c_int
    return recvmmsg, sendmmsg


_CALLS = _libc_calls()


def socketcan_socket(bus: Any) -> socket.socket | None:
    """The CAN_RAW socket of a python-can ``SocketcanBus`` (None for any other bus)."""
    sock = getattr(bus, "socket", None)
    if type(bus).__name__ != "SocketcanBus" or not isinstance(sock, socket.socket):
        return None
    return sock


class BatchReceiver:
    """``read()``: every frame queued on ``sock`` (up to ``batch`` per call), one system call.

    Returns a list of ``(can.Message, drops)`` in the kernel's order; ``drops`` is the socket's
    ``SO_RXQ_OVFL`` counter carried by that frame (None when the socket did not ask for it).
    An empty list: nothing was queued. ``OSError`` other than "nothing queued" is raised.
    """

    def __init__(self, sock: socket.socket, channel: str | None, *, batch: int = BATCH_FRAMES):
        if _CALLS is None:
            raise OSError(errno.ENOSYS, "recvmmsg is not available here")
        if not 1 <= batch <= 1024:
            raise ValueError(f"batch must be in 1..1024, got {batch}")
        self.sock, self.channel, self.batch = sock, channel, batch
        self._fd = sock.fileno()
        self._data = bytearray(CANFD_MTU * batch)
        self._control = bytearray(_CONTROL_BYTES * batch)
        self._data_c = (ctypes.c_char * len(self._data)).from_buffer(self._data)
        self._control_c = (ctypes.c_char * len(self._control)).from_buffer(self._control)
        base_d, base_c = ctypes.addressof(self._data_c), ctypes.addressof(self._control_c)
        self._iov = (_Iovec * batch)()
        self._msgs = (_Mmsghdr * batch)()
        for i in range(batch):
            self._iov[i].iov_base = base_d + i * CANFD_MTU
            self._iov[i].iov_len = CANFD_MTU
            h = self._msgs[i].msg_hdr
            h.msg_iov = ctypes.pointer(self._iov[i])
            h.msg_iovlen = 1
            h.msg_control = base_c + i * _CONTROL_BYTES
        from can.interfaces.socketcan.socketcan import dissect_can_frame  # the same parse as python-can's recv

        self._dissect = dissect_can_frame

    def read(self) -> list[tuple[can.Message, int | None]]:
        msgs = self._msgs
        for i in range(self.batch):  # the kernel writes back the lengths it used
            msgs[i].msg_hdr.msg_controllen = _CONTROL_BYTES
            msgs[i].msg_hdr.msg_flags = 0
        n = _CALLS[0](self._fd, msgs, self.batch, socket.MSG_DONTWAIT, None)
        if n < 0:
            err = ctypes.get_errno()
            if err in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                return []
            raise OSError(err, os.strerror(err))
        out = []
        data, control = self._data, self._control
        dissect, channel = self._dissect, self.channel
        for i in range(n):
            h = msgs[i].msg_hdr
            off = i * CANFD_MTU
            cf = bytes(data[off:off + msgs[i].msg_len])
            ts, drops = 0.0, None
            c, end = i * _CONTROL_BYTES, i * _CONTROL_BYTES + h.msg_controllen
            while c + _CMSG_HDR.size <= end:
                length, level, kind = _CMSG_HDR.unpack_from(control, c)
                if length < _CMSG_HDR.size:
                    break
                body = c + _CMSG_HDR.size
                if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack_from(control, body)
                    ts = sec + nsec * 1e-9
                elif level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL:
                    drops = _U32.unpack_from(control, body)[0]
                c += (length + _ALIGN - 1) & ~(_ALIGN - 1)
            can_id, can_dlc, flags, payload = dissect(cf)
            ext = bool(can_id & 0x80000000)
            out.append((can.Message(
                timestamp=ts, channel=channel, arbitration_id=can_id & (0x1FFFFFFF if ext else 0x7FF),
                is_extended_id=ext, is_remote_frame=bool(can_id & 0x40000000),
                is_error_frame=bool(can_id & 0x20000000), is_fd=len(cf) == CANFD_MTU,
                is_rx=not bool(h.msg_flags & socket.MSG_DONTROUTE), bitrate_switch=bool(flags & 0x01),
                error_state_indicator=bool(flags & 0x02), dlc=can_dlc, data=payload), drops))
        return out


def batch_receiver(bus: Any, *, batch: int = BATCH_FRAMES) -> Callable[[], list[can.Message]] | None:
    """For a python-can ``SocketcanBus``: a function returning every frame queued on its socket
    that ``bus.recv`` would return (python-side filters applied as python-can applies them), in
    one system call; None for any other bus, or where ``recvmmsg`` is missing."""
    sock = socketcan_socket(bus)
    if sock is None or _CALLS is None:
        return None
    reader = BatchReceiver(sock, getattr(bus, "channel", None) or None, batch=batch)
    if getattr(bus, "_is_filtered", False) or getattr(bus, "_filters", None) is None:
        return lambda: [m for m, _ in reader.read()]
    matches = bus._matches_filters
    return lambda: [m for m, _ in reader.read() if matches(m)]


def batch_sender(bus: Any) -> Callable[[Sequence[can.Message]], int] | None:
    """For a python-can ``SocketcanBus`` bound to a channel: ``send(frames) -> n``, the first
    ``n`` frames written in one ``sendmmsg`` (0 when the first could not be: the transmit queue
    is full, ``ENOBUFS``; the caller retries the rest its own way). None for any other bus."""
    sock = socketcan_socket(bus)
    if sock is None or _CALLS is None or not getattr(bus, "channel", ""):
        return None
    from can.interfaces.socketcan.socketcan import build_can_frame  # python-can's own packing

    fd = sock.fileno()
    sendmmsg = _CALLS[1]
    cap = 64
    iov = (_Iovec * cap)()
    msgs = (_Mmsghdr * cap)()
    for i in range(cap):
        msgs[i].msg_hdr.msg_iov = ctypes.pointer(iov[i])
        msgs[i].msg_hdr.msg_iovlen = 1

    def send(frames: Sequence[can.Message]) -> int:
        frames = frames[:cap]
        raw = [build_can_frame(f) for f in frames]
        buf = ctypes.create_string_buffer(b"".join(raw), sum(len(r) for r in raw) or 1)
        base = ctypes.addressof(buf)
        off = 0
        for i, r in enumerate(raw):
            iov[i].iov_base = base + off
            iov[i].iov_len = len(r)
            off += len(r)
        n = sendmmsg(fd, msgs, len(raw), socket.MSG_DONTWAIT)
        if n < 0:
            err = ctypes.get_errno()
            if err in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ENOBUFS, errno.EINTR):
                return 0
            raise can.CanOperationError(f"Failed to transmit: {os.strerror(err)}", err)
        return n

    return send
