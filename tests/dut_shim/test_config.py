"""ShimConfig: defaults, JSON/TOML round trips, and errors that name the field and the value."""

import json
import math

import pytest

from dut_shim import AlignmentConfig, ConfigError, DitherConfig, FaultConfig, ShimConfig
from dut_shim.cli import read_config

BASE = {"latitude_rad": 0.6347, "rate_hz": 100.0, "gyro_weight_rad": 1e-8, "accel_weight_mps": 1e-6}


def test_defaults_follow_the_documented_rules():
    cfg = ShimConfig(**BASE)
    a = cfg.alignment
    assert a.initial == "coarse" and a.coarse_duration_s == 30.0
    assert a.omega_c == pytest.approx(2 * math.pi * 2.0)
    assert a.settle_duration_s == pytest.approx(10.0 / (a.damping * a.omega_c))  # 10 / (zeta w_c)
    assert cfg.faults.e2e_window == 8 and cfg.faults.e2e_min_ok == 6 and cfg.faults.e2e_max_error == 1
    assert cfg.publish_period_ms is None  # the DBC's cycle times
    assert AlignmentConfig(initial="given").coarse_duration_s == 0.0
    assert isinstance(ConfigError("x"), ValueError)


def test_json_round_trip():
    cfg = ShimConfig(**BASE, height_m=120.0, publish_period_ms=50.0,
                     alignment=AlignmentConfig(start_s=5.0, initial="given", initial_heading_rad=1.0, fine_s=60.0,
                                               corner_hz=0.5, damping=0.9, settle_s=30.0),
                     faults=FaultConfig(max_lost_samples=2, restart="latch"),
                     dither=DitherConfig(mode="raw", frequency_hz=420.0))
    data = json.loads(json.dumps(cfg.to_dict()))
    assert ShimConfig.from_dict(data) == cfg
    assert data["alignment"]["coarse_s"] is None


def test_toml_file_for_an_operator(tmp_path):
    p = tmp_path / "shim.toml"
    p.write_text(
        "latitude_rad = 0.6347\nrate_hz = 100\ngyro_weight_rad = 1e-8\naccel_weight_mps = 1e-6\n"
        "[alignment]\nstart_s = 2\ncoarse_s = 30\nfine_s = 120\n[faults]\nrestart = \"latch\"\n"
    )
    cfg = read_config(p)
    assert cfg.rate_hz == 100.0 and cfg.alignment.coarse_s == 30.0 and cfg.faults.restart == "latch"
    j = tmp_path / "shim.json"
    j.write_text(json.dumps(cfg.to_dict()))
    assert read_config(j) == cfg


@pytest.mark.parametrize("text,suffix,needle", [
    ("{", ".json", "not valid JSON"),
    ("a = ", ".toml", "not valid TOML"),
    ("{}", ".yaml", "must end in .json or .toml"),
    ('{"latitude_rad": 0.6}', ".json", "rate_hz must be set"),
])
def test_bad_files(tmp_path, text, suffix, needle):
    p = tmp_path / f"c{suffix}"
    p.write_text(text)
    with pytest.raises(ConfigError, match=needle):
        read_config(p)
    with pytest.raises(ConfigError, match="cannot read"):
        read_config(tmp_path / "missing.json")


@pytest.mark.parametrize("change,needle", [
    ({"rate_hz": 5}, "rate_hz must be in 50..1000, got 5.0"),
    ({"latitude_rad": 1.6}, "latitude_rad must be within"),
    ({"gyro_weight_rad": 0}, "gyro_weight_rad must be in (0, 1e-3], got 0.0"),
    ({"accel_weight_mps": "1e-6"}, "accel_weight_mps must be a number, got '1e-6'"),
    ({"rate_hz": True}, "rate_hz must be a number, got True"),
    ({"publish_period_ms": 0.5}, "publish_period_ms must be in 1..10000, got 0.5"),
    ({"alignment": {"corner_hz": -1}}, "alignment.corner_hz must be > 0, got -1.0"),
    ({"alignment": {"initial": "magic"}}, "alignment.initial must be one of 'coarse', 'given', got 'magic'"),
    ({"alignment": {"coarse_s": -5}}, "alignment.coarse_s must be > 0"),
    ({"alignment": {"initial": "given", "coarse_s": 30}}, "alignment.coarse_s must be unset or 0"),
    ({"alignment": {"fine_s": 1.0}}, "alignment.settle_s must be < alignment.fine_s"),
    ({"alignment": {"corner_hz": 10.0}}, "alignment.corner_hz must keep the discrete loop stable"),
    ({"alignment": {"bogus": 1}}, "unknown key alignment.'bogus'"),
    ({"faults": {"e2e_min_ok": 9}}, "faults.e2e_min_ok must be in 1..faults.e2e_window (8), got 9"),
    ({"faults": {"max_lost_samples": 2.5}}, "faults.max_lost_samples must be an integer, got 2.5"),
    ({"faults": {"restart": "sometimes"}}, "faults.restart must be one of"),
    ({"faults": {"timeout_periods": 0.5}}, "faults.timeout_periods must be >= 1, got 0.5"),
    ({"dither": {"mode": "raw"}}, "dither.frequency_hz must be set with dither.mode = 'raw'"),
    ({"dither": {"mode": "raw", "frequency_hz": 400.0, "max_window_s": 0.001}}, "dither.max_window_s must cover"),
    ({"bogus": 1}, "unknown key 'bogus'"),
    ({"alignment": 3}, "alignment must be a table/object, got 3"),
])
def test_errors_name_the_field_and_the_value(change, needle):
    data = dict(BASE)
    data.update(change)
    with pytest.raises(ConfigError) as exc:
        ShimConfig.from_dict(data)
    assert needle in str(exc.value)
