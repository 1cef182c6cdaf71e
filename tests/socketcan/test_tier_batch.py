"""Batched SocketCAN system calls (dbc.socketcan_io) give what python-can gives, frame for frame.

One guest process opens python-can buses on one channel: frames sent by ``batch_sender``
(``sendmmsg``) and by python-can's ``send`` are read by python-can's ``recv`` on one bus and by
``batch_receiver`` (``recvmmsg``) and the bench's drop-counting reader on others. Every field
python-can sets (timestamp from the kernel, ID, flags, DLC, data, is_rx, channel) must be equal,
in the same order, for classic and FD frames, standard and extended IDs, beyond one batch.
"""

from __future__ import annotations

import json
import sys

import pytest

pytestmark = pytest.mark.socketcan

N_FRAMES = 150  # more than two batches of dbc.socketcan_io.BATCH_FRAMES (64)

CHECK = r"""
import json, sys
from dbc.engines import defer_mf4_engine; defer_mf4_engine()  # no MF4 here: python-can without asammdf (3 s in a guest)
import can
from dbc.socketcan_io import BATCH_FRAMES, batch_receiver, batch_sender
from bench.run.rx_socketcan import DropCountingReader

ch, n = sys.argv[1], int(sys.argv[2])
assert n > 2 * BATCH_FRAMES
ref = can.Bus(interface="socketcan", channel=ch, fd=True)
other = can.Bus(interface="socketcan", channel=ch, fd=True)
batch = batch_receiver(other)
reader = DropCountingReader(ch, fd=True)
tx = can.Bus(interface="socketcan", channel=ch, fd=True)
send = batch_sender(tx)
assert batch is not None and send is not None, "no recvmmsg/sendmmsg on python-can's socketcan bus"

def frame(i):
    fd = i % 3 == 0
    data = bytes((i + k) & 0xFF for k in range((i % 9) if not fd else (0, 12, 64, 8)[i % 4]))
    return can.Message(arbitration_id=(0x1ABCDE00 + i) if i % 5 == 0 else (0x100 + i) & 0x7FF,
                       is_extended_id=i % 5 == 0, is_fd=fd, bitrate_switch=fd and i % 2 == 0, data=data)

frames = [frame(i) for i in range(n)]
sent = 0
while sent < n:  # batches of up to 7 (a sample of the classic layout), the rest through python-can
    k = send(frames[sent:sent + 7])
    if k == 0:
        tx.send(frames[sent], timeout=1.0)
        k = 1
    sent += k

def fields(m):
    return [m.timestamp, m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.is_error_frame, m.is_fd,
            m.is_rx, m.bitrate_switch, m.error_state_indicator, m.dlc, bytes(m.data).hex(), m.channel]

want = []
while len(want) < n:
    m = ref.recv(timeout=5.0)
    assert m is not None, f"python-can received {len(want)} of {n}"
    want.append(fields(m))
got = []
while len(got) < n:
    more = batch()
    assert more or len(got) == n, f"batch_receiver returned nothing after {len(got)} of {n}"
    got.extend(fields(m) for m in more)
rd = []
while len(rd) < n:
    m = reader.recv(timeout=5.0)
    assert m is not None, f"the drop-counting reader received {len(rd)} of {n}"
    rd.append(fields(m))
print(json.dumps({"want": want, "got": got, "reader": rd, "dropped": reader.rx_dropped_frames,
                  "sent": [[f.arbitration_id, bytes(f.data).hex()] for f in frames]}))
"""


def test_batched_receive_and_send_equal_python_cans_own_frame_for_frame(socketcan_session, tmp_path):
    ch = socketcan_session.channels[1]
    r = socketcan_session.run([sys.executable, "-c", CHECK, ch, str(N_FRAMES)], timeout_s=180)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    want, got, reader = out["want"], out["got"], out["reader"]
    assert [[w[1], w[10]] for w in want] == out["sent"]  # python-can saw what was sent, in order
    # the same order and every field, the timestamps included (the kernel stamps a frame once on
    # receive and every socket gets a clone of it)
    assert got == want
    # the bench's reader: the same, its channel named as python-can names it
    assert reader == want
    assert out["dropped"] == 0
