"""dbc.cycles reads the streams' cycle times from the DBC text without cantools: the very numbers
cantools gives through dbc.load, for every stream of both shipped layouts."""

import pytest

import dbc
from dbc.contract import LAYOUTS
from dbc.cycles import _LAYOUTS, stream_cycles_ms


def test_layouts_are_the_contracts():
    assert _LAYOUTS == LAYOUTS


@pytest.mark.parametrize("layout", LAYOUTS)
def test_cycles_equal_cantools(layout):
    db = dbc.load(layout)
    expected = {s: tuple(m.cycle_time_ms for m in db.stream_messages(s)) for s in db.streams}
    assert stream_cycles_ms(layout) == expected


def test_unknown_layout_is_the_contracts_error():
    with pytest.raises(dbc.ContractError, match="layout must be one of"):
        stream_cycles_ms("nope")
