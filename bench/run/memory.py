"""The in-memory transport of an in-process lock-step run: python-can's ``virtual`` bus, bit for bit, without the bus.

A lock-step run needs no bus: it needs the frames the DUT's side of python-can's virtual bus would
receive, in the same order, with the same bytes, flags and timestamps. :class:`MemoryTransport`
gives exactly that (tests/bench/test_memory_transport.py runs every shipped scenario both ways and
compares the recording, the timeline, the truth and result.json byte for byte) without what the
virtual bus costs: a ``copy.deepcopy`` of every frame for every receiver, two locked queues, a
condition variable per frame.

What the virtual bus does, and this transport with it (``preserve_timestamps``, the DUT's bus
opened with ``receive_own_messages``):

- a frame the emulator sends arrives on the DUT's side with its own timestamp, the bus's channel
  name as ``channel`` and ``is_rx`` true; one the DUT sends arrives back with ``is_rx`` false;
- the DUT's side has one first-in first-out queue: the loop reads as many frames as were just
  sent, and whatever is left (a DUT that sent outside its tick) comes out first next time.

The difference: the frames are not copied. Each receiver (the DUT, the recorder, the monitor) gets
the very frame object the sender made, with ``channel`` and ``is_rx`` set on it as the bus would
have set them on its copy. Nothing downstream changes a received frame, and a sender never reuses
one (the emulator and the DUT make new frames for every sample and tick).

Nothing can be lost: the virtual bus's queues are unbounded, and so is this one.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Sequence

import can

__all__ = ["MemoryBus", "MemoryTransport"]


class MemoryBus(can.BusABC):
    """The DUT's bus in a memory transport: what the DUT sends is queued for the frame observers.

    A :class:`can.BusABC`, so a DUT built for python-can sends on it unchanged; ``recv`` reads the
    same queue (the loop reads it through :class:`MemoryTransport`)."""

    def __init__(self, channel: str, queue: deque | None = None):
        super().__init__(channel=channel)
        self.channel_info = f"in-memory lock-step bus {channel}"
        self._channel = channel
        self.queue: deque = queue if queue is not None else deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        msg.channel = self._channel
        msg.is_rx = False  # the DUT's own frame, received back (receive_own_messages)
        self.queue.append(msg)

    def _recv_internal(self, timeout: float | None):
        q = self.queue
        return (q.popleft() if q else None), False

    def shutdown(self) -> None:
        super().shutdown()
        self.queue.clear()


class MemoryTransport:
    """A :class:`bench.run.lockstep.Transport` equal to :class:`bench.run.lockstep.VirtualBusTransport`
    over python-can's virtual bus, without the bus (see the module docstring).

    ``sent(frames)`` is told of every batch handed to the bus (the emulator's
    ``Transmitter.count_sent``: its frames-sent counter, as its ``send`` would have counted them;
    nothing fails on this bus). ``bus`` is the DUT's :class:`MemoryBus` (the DUT sends on it).
    """

    def __init__(self, channel: str, sent: Callable[[Sequence[can.Message]], object] | None = None):
        self.channel = channel
        self._q: deque = deque()
        self.bus = MemoryBus(channel, self._q)
        self._sent = sent

    def deliver(self, frames: Sequence[can.Message]) -> Sequence[can.Message]:
        if self._sent is not None:
            self._sent(frames)
        ch = self.channel
        for m in frames:
            m.channel = ch
            m.is_rx = True
        q = self._q
        if not q:
            return frames
        q.extend(frames)  # frames the DUT sent outside its tick come out first, as on the bus
        return [q.popleft() for _ in range(len(frames))]

    def returned(self, out: Sequence[can.Message]) -> list[can.Message]:
        q = self._q
        n = min(len(out), len(q))
        if n == len(q):
            got = list(q)
            q.clear()
            return got
        return [q.popleft() for _ in range(n)]

    def drain(self) -> list[can.Message]:
        got = list(self._q)
        self._q.clear()
        return got

    def close(self) -> None:
        self.bus.shutdown()
