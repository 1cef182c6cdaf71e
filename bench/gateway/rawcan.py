"""The gateway's own SocketCAN channel: one raw socket that receives and sends, one syscall each way.

python-can's ``SocketcanBus.recv`` costs a ``select``, a ``recvmsg`` and clock reads per frame;
where a syscall is expensive (user-mode Linux, where the clock has no vDSO either) that is what
limits a forwarder. :class:`GatewaySocket` builds on the bench's drop-counting reader
(:class:`bench.run.rx_socketcan.DropCountingReader`: the kernel's receive timestamp, a large
receive buffer, the kernel's drop count) and adds:

- ``recv(timeout)``: a blocking ``recvmsg`` that the kernel ends after ``SO_RCVTIMEO`` (the
  gateway's stop-flag period) with nothing: one syscall per frame, none while idle but the timeout;
- ``send(frame)``: the frame packed as the kernel's ``struct can_frame`` / ``canfd_frame`` and
  written in one ``send``; a full transmit queue raises ``can.CanOperationError`` (the gateway
  retries to its deadline, then counts it).

The socket does not receive its own frames (CAN_RAW_RECV_OWN_MSGS is off by default), so what the
gateway sends on a side never comes back to it as that side's traffic.
"""

from __future__ import annotations

import socket
import struct

import can

from bench.run.rx_socketcan import (CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, CANFD_BRS, CANFD_ESI,
                                    DropCountingReader)

__all__ = ["GatewaySocket", "pack_frame"]

_HEADER = struct.Struct("=IBB1xB")  # can_id, len, flags, (pad), len8_dlc / res1: as python-can writes it
_TIMEVAL = struct.Struct("@ll")
CANFD_FDF = 0x04  # "this is a CAN FD frame" in canfd_frame.flags (Linux >= 5.14; older kernels ignore it)
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


def pack_frame(m: can.Message) -> bytes:
    """A frame as the kernel's ``struct can_frame`` (16 bytes) or ``struct canfd_frame`` (72 bytes),
    byte for byte what python-can's SocketCAN interface writes for it."""
    can_id = m.arbitration_id
    if m.is_extended_id:
        can_id |= CAN_EFF_FLAG
    if m.is_remote_frame:
        can_id |= CAN_RTR_FLAG
    if m.is_error_frame:
        can_id |= CAN_ERR_FLAG
    data = bytes(m.data or b"")
    flags = (CANFD_FDF if m.is_fd else 0) | (CANFD_BRS if m.bitrate_switch else 0) \
        | (CANFD_ESI if m.error_state_indicator else 0)
    length = m.dlc if m.is_remote_frame else next(n for n in _FD_LENGTHS if n >= len(data))
    return _HEADER.pack(can_id, length, flags, m.dlc) + data.ljust(64 if m.is_fd else 8, b"\0")


class GatewaySocket(DropCountingReader):
    """A SocketCAN channel for the gateway: ``recv`` / ``send`` / ``shutdown`` like a python-can bus."""

    def __init__(self, channel: str, *, fd: bool = False, recv_timeout_s: float = 0.05):
        super().__init__(channel, fd=fd)
        sec = int(recv_timeout_s)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO,
                              _TIMEVAL.pack(sec, int((recv_timeout_s - sec) * 1e6)))
        self.channel_info = f"SocketCAN (the gateway's raw socket): {channel}"

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or None after the socket's receive timeout (``timeout`` is that, fixed at open)."""
        try:
            return self._read_one()
        except can.CanOperationError as err:
            if isinstance(err.__cause__, BlockingIOError):  # SO_RCVTIMEO ran out: nothing came
                return None
            raise

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.send(pack_frame(msg))
        except OSError as err:
            raise can.CanOperationError(f"sending on {self.channel}: {err.strerror or err}") from err
