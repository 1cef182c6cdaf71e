from pathlib import Path

from dbc.busload import classic_frame_bits
from dbc.docgen import render

ROOT = Path(__file__).resolve().parents[2]


def test_wire_contract_doc_is_current():
    doc = ROOT / "docs" / "wire-contract.md"
    assert doc.read_text() == render(), "docs/wire-contract.md is stale: run `imu-bench wiredoc`"


def test_frame_bits_match_the_brief():
    # can.md section 3: 8-byte classical frame 111 bits unstuffed, 135 worst case; 29-bit ID 67 + 8n.
    assert classic_frame_bits(8, stuffing=False) == 111
    assert classic_frame_bits(8) == 135
    assert classic_frame_bits(8, extended=True, stuffing=False) == 131
    # 3,704 worst-case 8-byte frames per second at 500 kbit/s
    assert int(500_000 / classic_frame_bits(8)) == 3703  # 3703.7: the brief rounds up
