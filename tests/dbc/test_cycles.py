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


def test_the_file_read_is_the_contracts():
    # dbc.cycles reads the file beside it; dbc.contract.dbc_path names the one cantools loads
    from pathlib import Path

    import dbc.cycles
    from dbc.contract import dbc_path

    for layout in LAYOUTS:
        assert (Path(dbc.cycles.__file__).parent / "files" / f"imu_{layout}.dbc").resolve() == dbc_path(layout).resolve()
