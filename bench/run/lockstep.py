"""THE lock-step frame loop, written once: source -> transport -> DUT -> observers.

One step is one IMU sample on the IMU time base (sample ``k`` at ``t_s = k dt``) and the frames
the source puts on the wire for it. For every step the loop

1. hands the step's frames to the transport, which delivers them to the DUT's side (through
   python-can's ``virtual`` bus in a run, directly in a replay) and gives back the frames as
   received;
2. gives each received frame to every frame observer (``on_frame(frame)``: the recorder, the
   monitor, a tracer; python-can's ``Listener`` with a shorter name; or, to an observer with
   ``on_frames(frames)``, the received frames at once, before the DUT sees them) and to the DUT
   (``dut.on_frame(frame, t_s)``);
3. ticks the DUT once (``dut.tick(t_s)``); its frames, as the transport returns them (read back
   from the bus when the DUT sends on it), go to the frame observers, and the tick observers get
   ``on_tick(step, dut, out)`` with the frames the tick returned.

After a step marked ``block_end`` (the last sample of a generated chunk) and at the end, whatever
is still pending on the transport is drained to the frame observers, and block observers get
``on_block_end(step)``. ``stop()`` is consulted before each step is taken from the source; a
stopped loop drains, and says so in its :class:`LockstepStats`.

Sources: :func:`emulator_steps` (the emulator's generator and transmitter, faults applied by the
transmitter's hook) and :func:`timestamped_steps` (frames with IMU times, e.g. from a log: each
frame goes to the step of its sample, a late one to the next step). Transports:
:class:`VirtualBusTransport`, :class:`DirectTransport` and, in bench.run.memory, the in-memory
``MemoryTransport`` (the virtual bus's frames, bit for bit, without the bus).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Iterable, Iterator, NamedTuple, Protocol, Sequence, Union, runtime_checkable

if TYPE_CHECKING:  # frames and buses are python-can's; this module only passes them on
    import can

__all__ = [
    "BlockObserver", "DirectTransport", "Dut", "FrameObserver", "LockstepStats", "Observer", "Step", "TickObserver", "Transport",
    "VirtualBusTransport",
    "emulator_steps", "run_lockstep", "timestamped_steps",
]


class Step(NamedTuple):
    """One IMU sample: its index ``k``, its time ``t_s`` (IMU time base) and the frames sent for it."""

    k: int
    t_s: float
    frames: Sequence[can.Message]
    block_end: bool = False  # the transport is drained after this step


class Dut(Protocol):
    """The device under test as the loop drives it (dut_shim.Shim has this shape)."""

    def on_frame(self, frame: can.Message, now_s: float) -> None: ...

    def tick(self, now_s: float) -> Sequence[can.Message]: ...


@runtime_checkable
class FrameObserver(Protocol):
    """Sees every frame on the DUT's side of the transport, in bus order."""

    def on_frame(self, frame: can.Message) -> None: ...


@runtime_checkable
class TickObserver(Protocol):
    """Sees the DUT after each tick, with the frames that tick returned (a tracer)."""

    def on_tick(self, step: Step, dut: Dut, out: Sequence[can.Message]) -> None: ...


@runtime_checkable
class BlockObserver(Protocol):
    """Told when a block of steps is done and drained (a progress bar)."""

    def on_block_end(self, step: Step) -> None: ...


class Transport(Protocol):
    """Carries a step's frames to the DUT's side and the DUT's frames back to the observers."""

    def deliver(self, frames: Sequence[can.Message]) -> Iterable[can.Message]: ...

    def returned(self, out: Sequence[can.Message]) -> Iterable[can.Message]: ...

    def drain(self) -> Iterable[can.Message]: ...


class DirectTransport:
    """No bus: the DUT and the observers get the source's frames and the DUT's own frame objects."""

    def deliver(self, frames: Sequence[can.Message]) -> Sequence[can.Message]:
        return frames

    def returned(self, out: Sequence[can.Message]) -> Sequence[can.Message]:
        return out

    def drain(self) -> tuple:
        return ()


class VirtualBusTransport:
    """python-can's ``virtual`` bus, which delivers synchronously: the frames ``send`` put on the
    bus wait on ``rx_bus`` right after it returns, and so do the DUT's own frames when it sends
    on ``rx_bus`` (opened with ``receive_own_messages``). ``send(frames)`` is the sender's (the
    emulator's ``Transmitter.send``: retries, counts drops); a frame it had to drop is simply not
    there. ``purge`` buses (the sender's own, which receives the DUT's frames unread) are emptied
    on every drain.
    """

    def __init__(self, send: Callable[[Sequence[can.Message]], object], rx_bus: can.BusABC,
                 purge: Sequence[can.BusABC] = ()):
        self._send = send
        self._recv = rx_bus.recv
        self._purge = tuple(purge)

    def _read(self, n: int) -> list[can.Message]:
        got = []
        recv = self._recv
        for _ in range(n):
            m = recv(0)
            if m is None:  # a frame the sender had to drop (or a DUT that does not send on the bus)
                break
            got.append(m)
        return got

    def deliver(self, frames: Sequence[can.Message]) -> list[can.Message]:
        self._send(frames)
        return self._read(len(frames))

    def returned(self, out: Sequence[can.Message]) -> list[can.Message]:
        return self._read(len(out))

    def drain(self) -> list[can.Message]:
        got = []
        m = self._recv(0)
        while m is not None:
            got.append(m)
            m = self._recv(0)
        for bus in self._purge:
            while bus.recv(0) is not None:
                pass
        return got


@dataclass
class LockstepStats:
    """What one loop did: steps run, frames the source produced, frames delivered and returned."""

    steps: int = 0
    source_frames: int = 0  # frames the source produced (before the transport: drops included)
    delivered_frames: int = 0  # frames the DUT's side received
    dut_frames: int = 0  # frames the DUT's ticks returned
    stopped: bool = False  # stop() ended the loop before the source did


Observer = Union[FrameObserver, TickObserver, BlockObserver]


def run_lockstep(source: Iterable[Step], transport: Transport, dut: Dut | None = None,
                 observers: Sequence[Observer] = (), *, stop: Callable[[], bool] | None = None) -> LockstepStats:
    """Run the loop (see the module docstring) until the source ends or ``stop()`` is true.

    ``observers`` may have any of ``on_frame(frame)``, ``on_tick(step, dut, out)`` and
    ``on_block_end(step)``; each is called in the order given. Without a DUT (an external one on
    a real bus) there is no delivery to it and no tick.
    """
    # an observer with on_frames(frames) gets the frames of each delivery, return and drain at once
    batch_obs = [o.on_frames for o in observers if hasattr(o, "on_frames")]
    frame_obs = [o.on_frame for o in observers if hasattr(o, "on_frame") and not hasattr(o, "on_frames")]
    tick_obs = [o.on_tick for o in observers if hasattr(o, "on_tick")]
    block_obs = [o.on_block_end for o in observers if hasattr(o, "on_block_end")]
    deliver, returned = transport.deliver, transport.returned
    dut_frame = dut.on_frame if dut is not None else None
    dut_tick = dut.tick if dut is not None else None
    stats = LockstepStats()
    step = None
    pending_drain = False
    it = iter(source)
    while True:
        if stop is not None and stop():
            stats.stopped = True
            break
        step = next(it, None)
        if step is None:
            break
        t = step.t_s
        frames = step.frames
        stats.steps += 1
        stats.source_frames += len(frames)
        got = deliver(frames)
        if not isinstance(got, (list, tuple)):
            got = list(got)
        stats.delivered_frames += len(got)
        for b in batch_obs:
            b(got)
        if frame_obs:
            for m in got:
                for f in frame_obs:
                    f(m)
                if dut_frame is not None:
                    dut_frame(m, t)
        elif dut_frame is not None:
            for m in got:
                dut_frame(m, t)
        if dut_tick is not None:
            out = dut_tick(t)
            stats.dut_frames += len(out)
            back = returned(out)
            if batch_obs:
                if not isinstance(back, (list, tuple)):
                    back = list(back)
                for b in batch_obs:
                    b(back)
            for m in back:
                for f in frame_obs:
                    f(m)
            for f in tick_obs:
                f(step, dut, out)
        if step.block_end:
            _drain(transport, frame_obs, batch_obs, block_obs, step)
            pending_drain = False
        else:
            pending_drain = True
    if pending_drain or stats.stopped:
        _drain(transport, frame_obs, batch_obs, block_obs, step)
    return stats


def _drain(transport: Transport, frame_obs: list, batch_obs: list, block_obs: list, step: Step | None) -> None:
    got = list(transport.drain())
    if got:
        for b in batch_obs:
            b(got)
        for m in got:
            for f in frame_obs:
                f(m)
    if step is not None:
        for f in block_obs:
            f(step)


def emulator_steps(generator, transmitter, n_samples: int, *, chunk_samples: int = 4096,
                   on_chunk: Callable[[object], None] | None = None) -> Iterator[Step]:
    """Steps from the emulator: ``generator.next_chunk`` in chunks of ``chunk_samples`` (each given
    to ``on_chunk`` first, e.g. for the truth), each sample's frames from
    ``transmitter.frames_for_sample`` (faults applied), made only when the loop takes the step."""
    done = 0
    while done < n_samples:
        chunk = generator.next_chunk(min(chunk_samples, n_samples - done))
        if on_chunk is not None:
            on_chunk(chunk)
        n = len(chunk.k)
        t_s, ks = chunk.t_s.tolist(), chunk.k.tolist()  # Python numbers, as int() and float() gave
        frames_for = transmitter.frames_for_sample
        last = n - 1
        for i in range(n):
            yield Step(ks[i], t_s[i], frames_for(chunk, i), i == last)
        done += n


def timestamped_steps(items: Iterable[tuple[float, can.Message | None]], rate_hz: float, *,
                      skip: Callable[[can.Message], bool] | None = None,
                      n_samples: int | None = None) -> Iterator[Step]:
    """Steps from frames stamped with IMU time (a recording, a stimulus), for a lock-step replay.

    A frame's sample is ``max(1, round(t_s * rate_hz))``; steps run k = 1, 2, ... with
    ``t_s = k dt`` (the emulator's floats), one for every sample up to the last frame's (or
    ``n_samples``, if later), frames in their input order. A frame stamped at or before a step
    already taken arrived late: it goes to the next step. ``None`` items are skipped; frames for
    which ``skip(frame)`` is true (a recording's own DUT output) are not delivered but still mark
    time.
    """
    dt = 1.0 / rate_hz
    cur = 1
    pending: list[can.Message] = []
    k_last = 0
    for t_s, frame in items:
        if frame is None:
            continue
        k = max(1, int(round(t_s * rate_hz)))
        k_last = max(k_last, k)
        if skip is not None and skip(frame):
            continue
        if k > cur:
            yield Step(cur, cur * dt, pending)
            for j in range(cur + 1, k):
                yield Step(j, j * dt, ())
            cur, pending = k, []
        pending.append(frame)
    k_end = max(k_last, n_samples or 0)
    if cur <= k_end:
        yield Step(cur, cur * dt, pending)
    for j in range(cur + 1, k_end + 1):
        yield Step(j, j * dt, ())
