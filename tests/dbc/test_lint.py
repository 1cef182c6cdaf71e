"""DBC lint: every shipped DBC loads strictly, declares E2E, cycle times, comments; real peers read it."""

import sys

import cantools
import pytest

import dbc


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_strict_load_and_e2e_declared(layout):
    c = dbc.load(layout)
    db = cantools.database.load_file(str(c.path), strict=True)
    assert len(db.messages) == len(c.messages)
    for m in c.messages:
        cm = db.get_message_by_name(m.name)
        assert cm.cycle_time and cm.cycle_time > 0, m.name
        attrs = cm.dbc.attributes
        for a in ("E2EProfile", "E2EDataID", "E2ECounterSignal", "E2ECRCSignal", "Stream"):
            assert a in attrs, (m.name, a)
        assert attrs["E2ECounterSignal"].value in [s.name for s in cm.signals]
        assert attrs["E2ECRCSignal"].value in [s.name for s in cm.signals]
        assert cm.comment, m.name
        for s in cm.signals:
            assert s.comment, (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
        assert m.is_fd == (layout == "fd")
    ids = [m.frame_id for m in c.messages]
    assert len(ids) == len(set(ids))
    data_ids = [m.e2e.data_id for m in c.messages]
    assert len(data_ids) == len(set(data_ids))


def test_layouts_carry_the_same_signal_names():
    a, b = dbc.load("classic"), dbc.load("fd")
    assert set(a.streams) == set(b.streams)
    for stream in a.streams:
        assert set(a.stream_signals(stream)) == set(b.stream_signals(stream)), stream


@pytest.mark.parametrize("layout", dbc.LAYOUTS)
def test_cantools_dump_reads_every_dbc(layout, monkeypatch, capsys):
    # `cantools dump FILE` through cantools' own command line (cantools._main, what its console
    # script calls), in this process: a process of its own would spend a second importing what this
    # one has imported already
    monkeypatch.setattr(sys, "argv", ["cantools", "dump", str(dbc.dbc_path(layout))])
    try:
        cantools._main()
    except SystemExit as e:  # its errors leave through sys.exit
        pytest.fail(f"cantools dump exited with {e.code!r}: {capsys.readouterr().err}")
    assert "IMU_STATUS" in capsys.readouterr().out


def test_missing_file(tmp_path):
    with pytest.raises(dbc.ContractError, match="not found"):
        dbc.load_file(tmp_path / "nope.dbc")


def test_malformed_file(tmp_path):
    p = tmp_path / "bad.dbc"
    p.write_text('VERSION ""\nBO_ 256 X: 8 IMU\n SG_ broken : 0|8@1+ (1,0 [0|255] "" IMU\n')
    with pytest.raises(dbc.ContractError, match="not a valid DBC"):
        dbc.load_file(p)


def test_missing_e2e_attribute(tmp_path):
    text = dbc.dbc_path("classic").read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith('BA_ "E2EProfile" BO_ 272 ')]
    p = tmp_path / "noe2e.dbc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(dbc.ContractError, match="IMU_STATUS: missing E2EProfile"):
        dbc.load_file(p)
