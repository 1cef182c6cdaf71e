"""``--record DIR``: both sides of the gateway in candump logs, and a manifest of what it changed.

The directory is claimed like a run's (:func:`bench.store.rundir.claim`: made or empty, locked for
the gateway's life, never over data it did not create) and holds:

- ``from.log``: every frame on the IMU's bus: the IMU's as received (``R``) and the INS
  computer's as the gateway sent them there (``T``);
- ``to.log``: every frame on the INS computer's bus: the IMU's after the faults (``T``) and the
  INS computer's as received (``R``);
- ``manifest.json`` (atomic; "running" from the start, "complete" or "interrupted" at the end):
  the command, the buses, the fault plan, and at the end the summary (frames per direction, bus
  errors, latency inside the gateway) and each fault's record: its definition, its trigger and
  the window it got, and its touch records (sample k, t_s, frame ID, message, action).

The logs are python-can's candump format (``can.LogReader`` reads them, can-utils' ``canplayer``
plays them), each under the channel name of its bus. Frames are written by one thread of their
own, so a forwarding thread only queues a reference; the logs are flushed at least every 0.2 s.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from bench.run.recorder import Manifest
from bench.store.rundir import RunDir, claim

if TYPE_CHECKING:  # frames are python-can's; this module only reads them
    import can

__all__ = ["FROM_LOG", "GatewayRecord", "MANIFEST", "TO_LOG", "candump_line"]

FROM_LOG, TO_LOG, MANIFEST = "from.log", "to.log", "manifest.json"
_CAN_ERR_FLAG_BUSERROR = 0x20000000 | 0x00000080  # python-can's canutils writer: CAN_ERR_FLAG | CAN_ERR_BUSERROR
_FLUSH_S = 0.2


def candump_line(frame: can.Message, ts: float, channel: str, is_rx: bool) -> str:
    """One line as python-can's ``CanutilsLogWriter`` writes it (``candump -L`` format)."""
    if frame.is_error_frame:
        return f"({ts:f}) {channel} {_CAN_ERR_FLAG_BUSERROR:08X}#{bytes(frame.data).hex().upper()}\n"
    ident = f"{frame.arbitration_id:08X}" if frame.is_extended_id else f"{frame.arbitration_id:03X}"
    eol = " R\n" if is_rx else " T\n"
    if frame.is_remote_frame:
        return f"({ts:f}) {channel} {ident}#R{eol}"
    if frame.is_fd:
        flags = (1 if frame.bitrate_switch else 0) | (2 if frame.error_state_indicator else 0)
        return f"({ts:f}) {channel} {ident}##{flags:X}{bytes(frame.data).hex().upper()}{eol}"
    return f"({ts:f}) {channel} {ident}#{bytes(frame.data).hex().upper()}{eol}"


class _Log:
    def __init__(self, path: Path, channel: str):
        self.path = path
        self.channel = channel
        self.file = open(path, "w", encoding="ascii")
        self.last_ts: float | None = None
        self.frames = 0

    def write(self, frame: can.Message, ts: float | None, is_rx: bool) -> None:
        if self.last_ts is None:
            self.last_ts = ts or 0.0
        if ts is None or ts < self.last_ts:  # python-can's rule: never backwards in one log
            ts = self.last_ts
        self.last_ts = ts
        self.file.write(candump_line(frame, ts, self.channel, is_rx))
        self.frames += 1


class GatewayRecord:
    """The claimed directory, the two logs, their writer thread and the manifest."""

    def __init__(self, path: Path, *, imu_channel: str, ins_channel: str, content: dict, flag: str = "--record"):
        self.path = Path(path)
        self.run_dir: RunDir = claim(self.path, flag=flag)
        try:
            self.logs = {"imu": _Log(self.path / FROM_LOG, imu_channel), "ins": _Log(self.path / TO_LOG, ins_channel)}
            self.manifest = Manifest(self.path / MANIFEST, {"kind": "gateway", **content,
                                                             "logs": {"imu_side": FROM_LOG, "ins_side": TO_LOG}})
        except BaseException:
            self._close_logs()
            self.run_dir.discard_if_nothing_recorded(FROM_LOG)
            self.run_dir.release()
            raise
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._writer, name="gateway-recorder", daemon=True)
        self._thread.start()
        self.write_error: str | None = None
        self.closed = False

    def __call__(self, side: str, frame: can.Message, ts: float | None, is_rx: bool) -> None:
        """The gateway's recorder hook: queue one frame for the log of ``side`` ("imu" or "ins")."""
        self._q.put((side, frame, ts, is_rx))

    def _writer(self) -> None:
        logs, q = self.logs, self._q
        while True:
            try:
                item = q.get(timeout=_FLUSH_S)
            except queue.Empty:
                self._flush()
                continue
            if item is None:
                break
            try:
                logs[item[0]].write(item[1], item[2], item[3])
            except (OSError, ValueError) as err:  # a full disk: said in the manifest, forwarding goes on
                if self.write_error is None:
                    self.write_error = f"{type(err).__name__}: {err}"
            if q.empty():
                self._flush()

    def _flush(self) -> None:
        for log in getattr(self, "logs", {}).values():
            try:
                log.file.flush()
            except (OSError, ValueError) as err:
                if self.write_error is None:
                    self.write_error = f"{type(err).__name__}: {err}"

    def _close_logs(self) -> None:
        for log in getattr(self, "logs", {}).values():
            try:
                log.file.close()
            except OSError as err:
                if getattr(self, "write_error", None) is None:
                    self.write_error = f"{type(err).__name__}: {err}"

    def frames(self) -> dict:
        return {log.path.name: log.frames for log in self.logs.values()}

    def finish(self, status: str, **content) -> None:
        """Drain the queue, close the logs, write the final manifest, release the directory."""
        if self.closed:
            return
        self.closed = True
        self._q.put(None)
        self._thread.join()
        self._close_logs()
        self.manifest.finish(status, frames_logged={FROM_LOG: self.logs["imu"].frames, TO_LOG: self.logs["ins"].frames},
                             log_write_error=self.write_error, **content)
        self.run_dir.commit()
        self.run_dir.release()

    def abandon(self, err: BaseException) -> None:
        """Failed before the first frame was forwarded: nothing is left behind (the directory was empty or new)."""
        if self.closed:
            return
        self.closed = True
        self._q.put(None)
        self._thread.join()
        self._close_logs()
        if not self.run_dir.discard_if_nothing_recorded(FROM_LOG):
            self.manifest.finish("failed", error=str(err).splitlines()[0] if str(err) else type(err).__name__)
        self.run_dir.release()
