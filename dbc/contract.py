"""Load the wire contract (strictly, cached) and describe its messages by name."""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import cantools

from dbc.e2e import PROFILES, E2EConfig
from dbc.errors import ContractError

LAYOUTS = ("classic", "fd")
SAMPLE_COUNTER = "SampleCounter"


@dataclass(frozen=True)
class SignalSpec:
    """One signal as the codec needs it: little-endian bit field with scale and offset."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str
    comment: str
    is_integer: bool  # scale 1, offset 0: decoded as int

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1


@dataclass(frozen=True)
class MessageSpec:
    name: str
    frame_id: int
    is_extended_id: bool
    length: int
    is_fd: bool
    bitrate_switch: bool
    cycle_time_ms: int
    stream: str
    signals: tuple[SignalSpec, ...]  # every signal, E2E ones included
    payload_signals: tuple[str, ...]  # without CRC and counter
    e2e: E2EConfig
    comment: str


def _attr(msg, name, default=None):
    a = msg.dbc.attributes.get(name) if msg.dbc is not None else None
    if a is None:
        return default
    return a.value


class Contract:
    """A loaded, validated DBC: message specs by name and by ID, streams, codec factories."""

    def __init__(self, path: Path, layout: str, db: cantools.database.can.Database):
        self.path = Path(path)
        self.layout = layout
        self.db = db
        self.sha256 = hashlib.sha256(self.path.read_bytes()).hexdigest()
        specs: dict[str, MessageSpec] = {}
        for msg in db.messages:
            specs[msg.name] = _message_spec(self.path, msg)
        self._specs = specs
        self.by_id = {(s.frame_id, s.is_extended_id): s for s in specs.values()}
        streams: dict[str, list[str]] = {}
        for s in specs.values():
            streams.setdefault(s.stream, []).append(s.name)
        self.streams: dict[str, tuple[str, ...]] = {k: tuple(v) for k, v in streams.items()}
        self.is_fd = any(s.is_fd for s in specs.values())
        for stream, names in self.streams.items():
            if len(names) > 1:
                for n in names:
                    if SAMPLE_COUNTER not in specs[n].payload_signals:
                        raise ContractError(
                            f"{self.path.name}: message {n} of multi-frame stream {stream} has no "
                            f"{SAMPLE_COUNTER} signal to tie its frames together"
                        )

    def spec(self, name: str) -> MessageSpec:
        try:
            return self._specs[name]
        except KeyError:
            raise ContractError(f"{self.path.name}: no message named {name!r}") from None

    @property
    def messages(self) -> tuple[MessageSpec, ...]:
        return tuple(self._specs.values())

    def stream_messages(self, stream: str) -> tuple[MessageSpec, ...]:
        try:
            return tuple(self._specs[n] for n in self.streams[stream])
        except KeyError:
            raise ContractError(f"{self.path.name}: no stream named {stream!r}") from None

    def stream_signals(self, stream: str) -> tuple[str, ...]:
        out: list[str] = []
        for m in self.stream_messages(stream):
            for s in m.payload_signals:
                if s not in out:
                    out.append(s)
        return tuple(out)

    def stream_of(self, message_name: str) -> str:
        return self.spec(message_name).stream

    def encoder(self):
        from dbc.codec import Encoder

        return Encoder(self)

    def checker(self):
        from dbc.codec import Checker

        return Checker(self)

    def __repr__(self) -> str:
        return f"Contract({self.layout!r}, {self.path.name}, {len(self._specs)} messages)"


def _message_spec(path: Path, msg) -> MessageSpec:
    where = f"{path.name}: message {msg.name}"
    profile_name = _attr(msg, "E2EProfile", "")
    if not profile_name:
        raise ContractError(f"{where}: missing E2EProfile attribute (every message must declare its E2E protection)")
    if profile_name not in PROFILES:
        raise ContractError(f"{where}: E2EProfile {profile_name!r} is not supported (use one of {', '.join(PROFILES)})")
    profile = PROFILES[profile_name]
    data_id = _attr(msg, "E2EDataID")
    if data_id is None or not 0 <= int(data_id) <= 0xFFFF:
        raise ContractError(f"{where}: E2EDataID must be a 16-bit value, got {data_id!r}")
    stream = _attr(msg, "Stream", "")
    if not stream:
        raise ContractError(f"{where}: missing Stream attribute")
    cycle = msg.cycle_time
    if not cycle or cycle <= 0:
        raise ContractError(f"{where}: GenMsgCycleTime must be > 0 ms, got {cycle!r}")
    sigs = []
    for s in msg.signals:
        if s.byte_order != "little_endian":
            raise ContractError(f"{where}: signal {s.name} is big-endian; the contract codec supports Intel (little-endian) signals only")
        if s.is_float:
            raise ContractError(f"{where}: signal {s.name} is an IEEE float; the contract uses scaled integers")
        scale = float(s.scale)
        offset = float(s.offset)
        sigs.append(
            SignalSpec(
                name=s.name, start=s.start, length=s.length, signed=s.is_signed, scale=scale, offset=offset,
                minimum=s.minimum, maximum=s.maximum, unit=s.unit or "",
                comment=s.comment or "", is_integer=(scale == 1.0 and offset == 0.0),
            )
        )
        if not s.comment:
            raise ContractError(f"{where}: signal {s.name} has no comment")
    names = {s.name: s for s in sigs}
    counter_name = _attr(msg, "E2ECounterSignal", "")
    crc_name = _attr(msg, "E2ECRCSignal", "")
    for role, n, bits in (("counter", counter_name, profile.counter_bits), ("CRC", crc_name, profile.crc_bits)):
        if n not in names:
            raise ContractError(f"{where}: E2E {role} signal {n!r} not found")
        if names[n].length != bits or names[n].signed:
            raise ContractError(f"{where}: E2E {role} signal {n} must be unsigned {bits} bit for {profile.name}, got {names[n].length} bit")
    crc_sig = names[crc_name]
    if crc_sig.start % 8:
        raise ContractError(f"{where}: E2E CRC signal {crc_name} must be byte-aligned, starts at bit {crc_sig.start}")
    max_delta = int(_attr(msg, "E2EMaxDeltaCounter", 2))
    e2e = E2EConfig(profile=profile, data_id=int(data_id), counter_signal=counter_name, crc_signal=crc_name,
                    max_delta_counter=max_delta, crc_byte=crc_sig.start // 8,
                    counter_start_bit=names[counter_name].start)
    payload = tuple(s.name for s in sigs if s.name not in (counter_name, crc_name))
    brs = str(_attr(msg, "CANFD_BRS", "1")) == "1"
    return MessageSpec(
        name=msg.name, frame_id=msg.frame_id, is_extended_id=msg.is_extended_frame, length=msg.length,
        is_fd=bool(msg.is_fd), bitrate_switch=bool(msg.is_fd) and brs, cycle_time_ms=int(cycle), stream=stream,
        signals=tuple(sigs), payload_signals=payload, e2e=e2e, comment=msg.comment or "",
    )


def dbc_path(layout: str) -> Path:
    """The shipped .dbc file of a layout ("classic" or "fd")."""
    if layout not in LAYOUTS:
        raise ContractError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    return Path(str(resources.files("dbc.files").joinpath(f"imu_{layout}.dbc")))


@functools.lru_cache(maxsize=None)
def load(layout: str = "classic") -> Contract:
    """The shipped contract of a layout, loaded strictly and validated (cached)."""
    return load_file(dbc_path(layout), layout=layout)


@functools.lru_cache(maxsize=32)
def _load_cached(path: str, mtime_ns: int, layout: str | None) -> Contract:
    p = Path(path)
    try:
        db = cantools.database.load_file(str(p), database_format="dbc", strict=True)
    except Exception as err:  # cantools raises many types; all mean "not a valid DBC"
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ContractError(f"{p}: not a valid DBC file: {first}") from err
    if not db.messages:
        raise ContractError(f"{p}: DBC file defines no messages")
    if layout is None:
        layout = "fd" if any(m.is_fd for m in db.messages) else "classic"
    return Contract(p, layout, db)


def load_file(path: str | Path, layout: str | None = None) -> Contract:
    """A DBC file (a user's or a shipped one), loaded strictly and validated like the shipped ones."""
    p = Path(path)
    if not p.is_file():
        raise ContractError(f"DBC file not found: {p}")
    return _load_cached(str(p.resolve()), p.stat().st_mtime_ns, layout)
