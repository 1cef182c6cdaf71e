"""Fingerprints of whole runs, to compare two versions of the code (not a test: run it twice).

    python tests/dut_shim/run_fingerprints.py OUT.json [CASE ...]

Every shipped scenario (40 s), paper-thermal in each alignment mode, paper-fig6-8 with each fault
kind alone and all together, paper-fd with faults, and the full paper scenario, run in process:
per case the SHA-256 of frames.log (the virtual channel name error frames carry normalised: it
holds the process id), of its INS frames alone, of timeline.csv and of result.json without its
wall-clock fields and artifact paths. Run it before and after a change (for the old code, put
the old packages first on PYTHONPATH, the script's own folder being first on sys.path) and
compare the two JSON files: issue 19's fast paths left all 33 cases identical.
"""
import hashlib, json, re, sys, tempfile
import dbc, dut_shim
from pathlib import Path
from bench.run import runner
from bench.scenario import load_scenario, override

WALL = {"artifacts", "wall_s", "realtime_factor", "started", "finished", "created", "host", "python", "timestamp",
        "started_utc", "finished_utc", "elapsed_s", "duration_wall_s"}

def scrub(o):
    if isinstance(o, dict):
        return {k: scrub(v) for k, v in o.items() if k not in WALL and "wall" not in k and "utc" not in k.lower()
                and "time_utc" not in k}
    if isinstance(o, list):
        return [scrub(v) for v in o]
    return o

FAULTS = [
    {"kind": "drop", "target": "IMU_GYRO_X", "start_s": 8.0, "count": 3},
    {"kind": "drop", "target": "all", "start_s": 9.0, "rate": 0.2, "duration_s": 2.0},
    {"kind": "stall", "start_s": 12.0, "duration_s": 0.5},
    {"kind": "duplicate", "target": "all", "start_s": 13.0, "duration_s": 0.5},
    {"kind": "reorder", "target": "IMU_GYRO_X", "start_s": 14.0, "count": 3},
    {"kind": "delay", "target": "IMU_ACCEL_Y", "start_s": 15.0, "delay_s": 0.03, "count": 5},
    {"kind": "jitter", "target": "IMU_GYRO_Z", "start_s": 16.0, "max_s": 0.03, "duration_s": 1.0},
    {"kind": "corrupt", "target": "IMU_ACCEL_Y", "start_s": 17.0, "count": 5},
    {"kind": "corrupt_valid_crc", "target": "IMU_GYRO_X", "start_s": 18.0, "count": 2, "signal": "GyroCountX", "offset": 1000},
    {"kind": "freeze_counter", "target": "IMU_GYRO_X", "start_s": 19.0, "duration_s": 0.1},
    {"kind": "jump_counter", "target": "IMU_GYRO_X", "start_s": 20.0, "count": 1, "by": 3},
    {"kind": "wrong_dlc", "target": "IMU_GYRO_Y", "start_s": 21.0, "count": 2},
    {"kind": "wrong_id", "start_s": 22.0, "count": 2, "as_message": "IMU_GYRO_Y"},
    {"kind": "wrong_data_id", "start_s": 23.0, "count": 2},
    {"kind": "flood", "start_s": 24.0, "load": 0.05, "duration_s": 0.5},
    {"kind": "error_frames", "start_s": 25.0, "count": 3},
]

def cases():
    from bench.scenario import shipped
    names = sorted(p.stem for p in Path(shipped.__file__).parent.glob("*.toml"))
    for n in names:
        yield n, load_scenario(n), 40.0
    base = load_scenario("paper-fig6-8")
    for m in ("fixed-gain", "thermal", "rate-fit", "kalman"):
        yield f"paper-thermal/{m}", override(load_scenario("paper-thermal"), {"alignment.mode": m}), 40.0
    yield "paper-fig6-8+faults", override(base, {"faults": FAULTS}), 40.0
    for i, f in enumerate(FAULTS):
        yield f"paper-fig6-8+{f['kind']}{i}", override(base, {"faults": [f]}), 30.0
    yield "paper-fig6-8+restart", override(base, {"faults": [{"kind": "restart", "start_s": 10.0}],
                                               "dut.faults.restart": "restart"} if False else
                                        {"faults": [{"kind": "restart", "start_s": 10.0}]}), 40.0
    yield "paper-fd+faults", override(load_scenario("paper-fd"), {"faults": [
        {"kind": "drop", "target": "all", "start_s": 9.0, "rate": 0.2, "duration_s": 2.0},
        {"kind": "corrupt", "target": "all", "start_s": 12.0, "count": 5},
        {"kind": "stall", "start_s": 14.0, "duration_s": 0.5}]}), 30.0
    yield "paper-fig6-8/full", base, None

def main(out):
    print("dbc from", dbc.__file__, "dut_shim from", dut_shim.__file__, flush=True)
    res = {}
    only = sys.argv[2:] 
    for name, s, dur in cases():
        if only and name not in only:
            continue
        with tempfile.TemporaryDirectory() as d:
            r = runner.run(s, runner.RunOptions(out_dir=Path(d), plot=False, duration_s=dur))
            js = json.loads((Path(d) / "result.json").read_text())
            text = (Path(d) / "frames.log").read_text()
            # error frames name the bench's virtual channel, which carries the process id: normalised
            text = re.sub(r"imu-bench-\d+-\d+", "CHANNEL", text)
            log = hashlib.sha256(text.encode()).hexdigest()
            ins_ids = {m.frame_id for st in ("ins_state", "ins_attitude", "ins_diag") for m in dbc.load(s.imu.layout).stream_messages(st)}
            ins = [ln for ln in text.splitlines() if ln.split()[2].split("#")[0] and int(ln.split()[2].split("#")[0], 16) in ins_ids]
            ins_hash = hashlib.sha256("\n".join(ins).encode()).hexdigest()
            # the DUT's INS frames only (the frames.log lines whose ID is an INS message)
            res[name] = {"frames_log": log, "ins_frames": ins_hash, "n_ins_lines": len(ins), "result": hashlib.sha256(json.dumps(scrub(js), sort_keys=True).encode()).hexdigest(),
                         "timeline": hashlib.sha256((Path(d) / "timeline.csv").read_bytes()).hexdigest(), "verdict": js.get("verdict"), "ins": js.get("frames", {}).get("ins_received")}
        print(name, res[name], flush=True)
    Path(out).write_text(json.dumps(res, indent=1, sort_keys=True))

main(sys.argv[1])
