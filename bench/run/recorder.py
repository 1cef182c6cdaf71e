"""Record every frame of a run, both directions, streaming and in constant memory.

The log format follows the file extension through python-can's ``can.Logger`` (``.log``
candump format by default, also ``.asc``, ``.blf``, ``.csv``, ``.trc``). The manifest is
written at the start (status "running") and rewritten at the end ("complete" or
"interrupted"), so a killed run still says what it was.
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import platform
import signal
import sys
from importlib import metadata
from operator import attrgetter
from pathlib import Path

import can
import can.util

LOG_SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc", ".mf4")  # .mf4: the optional extra [mf4] (asammdf)
MF4_EXTRA = "pip install imu-can-bench[mf4]"


# what a data frame's line depends on, besides its timestamp and data (error and remote frames: python-can's line)
_HEAD_KEY = attrgetter("arbitration_id", "is_extended_id", "is_rx", "is_fd", "bitrate_switch", "error_state_indicator",
                       "channel", "is_error_frame", "is_remote_frame")


class CandumpWriter(can.CanutilsLogWriter):
    """python-can's candump-format (``.log``) writer, byte for byte, with a faster line builder.

    A bench run records every frame, so the writer is on the hot path: the channel name is
    resolved once per channel and a data frame's line is one f-string. Error and remote frames
    (rare) go through python-can's own ``on_message_received``. The output is what
    ``can.CanutilsLogWriter`` writes for the same frames (tests/bench/test_perf.py compares
    them) and reads back with ``can.LogReader``.
    """

    def __init__(self, file, channel: str = "vcan0", append: bool = False, aliases: dict[str, str] | None = None):
        super().__init__(file, channel=channel, append=append)
        self._channel_names: dict = dict(aliases or {})  # a channel written under another name
        # a data frame's line is "(ts) " + head + hex + tail; head and tail depend only on these
        self._heads: dict = {}
        self._last_ts: tuple = (None, "")  # the last timestamp and its text: a sample's frames share one

    def _channel_name(self, channel) -> str:
        try:
            return self._channel_names[channel]
        except KeyError:
            pass
        except TypeError:  # an unhashable channel: resolve it every time, as python-can does
            return self._resolve_channel(channel)
        name = self._channel_names[channel] = self._resolve_channel(channel)
        return name

    def _resolve_channel(self, channel) -> str:
        channel = channel if channel is not None else self.channel
        if isinstance(channel, int) or (isinstance(channel, str) and channel.isdigit()):
            channel = f"can{channel}"
        return f"{channel}"

    def write_frames(self, frames) -> None:
        """:meth:`on_message_received` for each frame, in order, as one write."""
        lines = []
        add = lines.append
        heads = self._heads
        last_ts, tss = self._last_ts
        first = self.last_timestamp
        for msg in frames:
            try:
                ht = heads.get(_HEAD_KEY(msg), 0)
            except TypeError:  # an unhashable channel: resolved every time
                ht = None if msg.is_error_frame or msg.is_remote_frame else self._head_tail(msg)
            if ht == 0:
                key = _HEAD_KEY(msg)
                ht = heads[key] = None if msg.is_error_frame or msg.is_remote_frame else self._head_tail(msg)
            if ht is None:  # an error or remote frame: python-can's own line
                if lines:
                    self.file.write("".join(lines))
                    lines.clear()
                self._special(msg)
                first = self.last_timestamp
                continue
            ts = msg.timestamp
            if first is None:
                first = self.last_timestamp = ts or 0.0
            if ts is None or ts < first:
                ts = first
            if ts != last_ts or type(ts) is not type(last_ts):
                last_ts, tss = ts, f"({ts:f}) "
            add(f"{tss}{ht[0]}{msg.data.hex().upper()}{ht[1]}")
        self._last_ts = (last_ts, tss)
        if lines:
            self.file.write("".join(lines))

    def _head_tail(self, msg: can.Message) -> tuple[str, str]:
        ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        eol = " R\n" if msg.is_rx else " T\n"
        if msg.is_fd:
            flags = (1 if msg.bitrate_switch else 0) | (2 if msg.error_state_indicator else 0)
            return f"{self._channel_name(msg.channel)} {ident}##{flags:X}", eol
        return f"{self._channel_name(msg.channel)} {ident}#", eol

    def _special(self, msg: can.Message) -> None:
        """An error or remote frame: python-can's own line, its channel under its alias (as every
        data frame's: a log of the in-process bus names vcan0, never the run's unique bus name)."""
        try:
            alias = self._channel_names.get(msg.channel) if msg.channel is not None else None
        except TypeError:
            alias = None
        if alias is not None:
            import copy

            msg = copy.copy(msg)
            msg.channel = alias
        super().on_message_received(msg)

    def on_message_received(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            self._special(msg)
            return
        first = self.last_timestamp
        ts = msg.timestamp
        if first is None:
            first = self.last_timestamp = ts or 0.0
        if ts is None or ts < first:
            ts = first
        ident = f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"
        eol = " R\n" if msg.is_rx else " T\n"
        if msg.is_fd:
            flags = (1 if msg.bitrate_switch else 0) | (2 if msg.error_state_indicator else 0)
            self.file.write(f"({ts:f}) {self._channel_name(msg.channel)} {ident}##{flags:X}{msg.data.hex().upper()}{eol}")
        else:
            self.file.write(f"({ts:f}) {self._channel_name(msg.channel)} {ident}#{msg.data.hex().upper()}{eol}")


def package_versions() -> dict[str, str]:
    out = {}
    for name in ("imu-can-bench", "python-can", "cantools", "numpy", "matplotlib"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    out["python"] = platform.python_version()
    return out


CHANNEL_NUMBER_LIMITS = {".blf": 0xFFFF, ".mf4": 0xFF}
"""Formats that number channels (python-can takes the trailing digits of the name): BLF in 16 bits,
MF4's BusChannel in 8."""


def numbered_channels(write, suffix: str):
    """A format that numbers channels (:data:`CHANNEL_NUMBER_LIMITS`): a frame whose channel gives
    no number in range (the in-process bus's long unique name ends in a large one) is written on
    the writer's default channel, as a copy (the frame is shared)."""
    import copy

    limit = CHANNEL_NUMBER_LIMITS[suffix]

    def on_frame(frame: can.Message) -> None:
        n = can.util.channel2int(frame.channel)
        if n is not None and 0 <= n < limit:
            write(frame)
            return
        f = copy.copy(frame)
        f.channel = None
        write(f)

    return on_frame


def require_mf4(where: str) -> None:
    """ASAM MDF 4 through python-can's MF4 writer and reader needs asammdf (an optional extra):
    without it, one line naming the setting and the extra; deferred at start (dbc.engines): loaded."""
    from bench.errors import InputError
    from dbc.engines import mf4_available

    if not mf4_available():
        raise InputError(f"{where}: .mf4 needs the asammdf package, the optional extra: {MF4_EXTRA}")


IN_PROCESS_CHANNEL = "vcan0"
"""The channel name an in-process run's candump log carries: an interface name can-utils accepts
(at most 15 characters), so ``canplayer -I frames.log`` replays the run onto vcan0 as it is."""


class Recorder:
    """A bus recording: frames to a python-can log, flushed regularly; counts per direction."""

    def __init__(self, path: Path, *, flush_every: int = 2000, channel_aliases: dict[str, str] | None = None):
        """``channel_aliases``: channels written under another name in a candump log (the
        in-process bus's unique name as :data:`IN_PROCESS_CHANNEL`, which can-utils can play)."""
        from bench.errors import InputError

        self.path = Path(path)
        if self.path.suffix.lower() not in LOG_SUFFIXES:
            raise InputError(f"log {self.path.name}: {self.path.suffix!r} is not a python-can log format ({', '.join(LOG_SUFFIXES)})")
        if self.path.suffix.lower() == ".mf4":
            require_mf4(f"log {self.path.name}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # candump format: python-can's writer with a faster line builder (same bytes); other formats: can.Logger
        self._writer = (CandumpWriter(self.path, aliases=channel_aliases) if self.path.suffix.lower() == ".log"
                        else can.Logger(str(self.path)))
        self._write_frame = self._writer.on_message_received
        self._write_many = getattr(self._writer, "write_frames", None)
        if self.path.suffix.lower() in CHANNEL_NUMBER_LIMITS:
            self._write_frame = numbered_channels(self._write_frame, self.path.suffix.lower())
        self._flush_every = max(1, int(flush_every))
        self._since_flush = 0
        self.frames = 0
        self.closed = False

    def on_frame(self, frame: can.Message) -> None:
        self._write_frame(frame)
        self.frames += 1
        self._since_flush += 1
        if self._since_flush >= self._flush_every:
            self.flush()

    def write_frames(self, frames) -> None:
        """Every frame of ``frames``, in order: :meth:`on_frame` for each, in one go."""
        n = len(frames)
        if not n:
            return
        if self._write_many is not None:
            self._write_many(frames)
        else:
            for f in frames:
                self._write_frame(f)
        self.frames += n
        self._since_flush += n
        if self._since_flush >= self._flush_every:
            self.flush()

    def batched(self) -> "_Batched":
        """This recorder as a lock-step observer taking a step's frames at once (``on_frames``)."""
        return _Batched(self)

    def flush(self) -> None:
        self._since_flush = 0
        f = getattr(self._writer, "file", None)
        if f is not None and hasattr(f, "flush") and not getattr(f, "closed", False):
            f.flush()

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._writer.stop()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Batched:
    """A recorder's ``write_frames`` as a lock-step ``on_frames`` observer."""

    __slots__ = ("on_frames",)

    def __init__(self, recorder: Recorder):
        self.on_frames = recorder.write_frames


class NullRecorder:
    """No recording (a results-only run): frames are seen and not kept; ``frames`` stays 0."""

    frames = 0
    closed = False

    def on_frame(self, frame) -> None:
        pass

    def on_frames(self, frames) -> None:
        pass

    def batched(self) -> "NullRecorder":
        return self

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self.closed = True


class TruthWriter:
    """The truth time series (CSV, streaming): t_s and the true attitude of every sample."""

    COLUMNS = ("k", "t_s", "roll_rad", "pitch_rad", "heading_rad", "gyro_temp_degC", "accel_temp_degC", "warming_up")

    def __init__(self, path: Path, every: int = 1):
        self.path = Path(path)
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(self.COLUMNS)
        self.every = max(1, int(every))

    # one row as csv.writer (the excel dialect: "," between, "\r\n" after, numbers never quoted) writes it
    _ROW = "%d,%.6f,%.12g,%.12g,%.12g,%.4f,%.4f,%d\r\n"

    def write_chunk(self, chunk) -> None:
        sl = slice(None, None, self.every)
        cols = (chunk.k[sl], chunk.t_s[sl], chunk.truth_roll_rad[sl], chunk.truth_pitch_rad[sl],
                chunk.truth_heading_rad[sl], chunk.gyro_temp_degC[sl], chunk.accel_temp_degC[sl],
                chunk.warming_up[sl])
        ks, ts, rs, ps, hs, gs, acs, ws = (c.tolist() for c in cols)
        ks = [int(k) for k in ks]
        ws = [int(w) for w in ws]
        self._f.write("".join(map(self._ROW.__mod__, zip(ks, ts, rs, ps, hs, gs, acs, ws))))
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


class Manifest:
    """manifest.json: what was run, with what, and whether it finished."""

    def __init__(self, path: Path, content: dict):
        self.path = Path(path)
        self.content = {"status": "running", "started_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(),
                        "argv": sys.argv, "host": platform.node(), "versions": package_versions(), **content}
        self.write()

    def update(self, **kw) -> None:
        self.content.update(kw)
        self.write()

    def finish(self, status: str, **kw) -> None:
        self.content.update(status=status, ended_utc=_dt.datetime.now(_dt.timezone.utc).isoformat(), **kw)
        self.write()

    def write(self) -> None:
        """Whole or not at all (temporary file, fsync, rename): a reader never sees half a manifest."""
        from bench.store.rundir import atomic_write_text

        atomic_write_text(self.path, json.dumps(self.content, indent=2, default=str) + "\n")


class StopSignals:
    """Turn SIGINT and SIGTERM into a flag while recording; the loop checks it after every step.

    Under the command-line entry points the process-wide :data:`bench.sigguard.GUARD` is installed
    from the first line of ``main()``; inside this block it only sets its flag (deferred), and a
    signal caught earlier (during start-up) stops the loop before its first step. Without the
    guard (library use) this installs flag handlers of its own for the block.
    """

    def __init__(self):
        from bench.sigguard import GUARD

        self._guard = GUARD
        self._own: str | None = None
        self._old = {}
        self._deferred = None

    @property
    def signal_name(self) -> str | None:
        return self._guard.caught if self._deferred is not None else self._own

    def __enter__(self):
        if self._guard.installed:
            self._deferred = self._guard.deferred()
            self._deferred.__enter__()
            return self
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old[s] = signal.signal(s, self._handle)
            except ValueError:  # not the main thread
                pass
        return self

    def _handle(self, signum, frame):
        if self._own is None:
            self._own = signal.Signals(signum).name

    @property
    def stopped(self) -> bool:
        return self.signal_name is not None

    def check(self) -> bool:
        """:attr:`stopped`, as a plain call (the loop asks before every step)."""
        if self._deferred is not None:
            return self._guard.caught is not None
        return self._own is not None

    def __exit__(self, *exc):
        if self._deferred is not None:
            self._deferred.__exit__(*exc)
        for s, h in self._old.items():
            signal.signal(s, h)
