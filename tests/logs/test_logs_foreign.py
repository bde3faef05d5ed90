"""Real autopilot logs: the samples made here (.tlog by MAVProxy, ArduPlane SITL DataFlash .bin, a .ulg)
through ``log info``, ``log import``, ``analyze``, ``replay --controller`` and ``view``; a run log exported
as a .tlog and read back by pymavlink's own ``mavlogdump.py``.

The samples and the commands that made them: ``tests/data/foreign/README.md``.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autopilot.cli import main
from logs import channels
from logs.errors import LogError, LogFormatError
from logs.foreign.convert import read_foreign, write_run_log
from logs.foreign.steps import held_on_plateaus
from logs.foreign.tlog_export import split_frames
from logs.reader import open_run

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data" / "foreign"
SIM_TLOG = DATA / "sim_mavproxy.tlog"
SITL_TLOG = DATA / "sitl_mavproxy.tlog"
BIN = DATA / "sitl.bin"
ULG = DATA / "sample.ulg"
SAMPLES = {"tlog": SITL_TLOG, "bin": BIN, "ulg": ULG}
ONE_MB = 1 << 20
IMPORTED = {c.topic: c for c in channels.IMPORTED_CHANNELS}


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    status = main(list(argv))
    out, err = capsys.readouterr()
    assert status == 0, f"autopilot {' '.join(argv)} exited {status}: {err}"
    return out


@pytest.fixture(scope="module")
def controller(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's controller at 50 Hz: the one that flew tests/data/sample_run.mcap, from which sample.ulg was made."""
    path = tmp_path_factory.mktemp("controller") / "paper.json"
    assert main(["design", "--out", str(path)]) == 0
    return path


def test_samples_are_small_and_documented() -> None:
    readme = (DATA / "README.md").read_text(encoding="utf-8")
    for path in (SIM_TLOG, SITL_TLOG, BIN, ULG):
        assert path.stat().st_size < ONE_MB, path
        assert path.name in readme


@pytest.mark.parametrize(
    ("path", "fmt", "sources"),
    [
        (
            SITL_TLOG,
            "tlog",
            {
                "target pitch_rad": "NAV_CONTROLLER_OUTPUT.nav_pitch",
                "output elevator_norm": "SERVO_OUTPUT_RAW.servo2_raw",
            },
        ),
        (
            SIM_TLOG,
            "tlog",
            {"output elevator_norm": "HIL_ACTUATOR_CONTROLS.controls[1]", "measurement pitch_rad": "ATTITUDE"},
        ),
        (
            BIN,
            "dataflash",
            {
                "target airspeed_m_s": "TECS.spdem",
                "target pitch_rad": "ATT.DesPitch",
                "output elevator_norm": "-AETR.Elev/4500",
            },
        ),
        (
            ULG,
            "ulog",
            {
                "target airspeed_m_s": "tecs_status.equivalent_airspeed_sp",
                "output throttle_norm": "vehicle_thrust_setpoint.xyz[0]",
            },
        ),
    ],
)
def test_each_reader_says_where_each_value_came_from(path: Path, fmt: str, sources: dict[str, str]) -> None:
    log = read_foreign(path)
    assert log.format == fmt
    for label, source in sources.items():
        assert log.sources[label] == source
    airspeed = log.measurement("airspeed_m_s")
    assert airspeed is not None and np.all(np.diff(airspeed.t_us) >= 0)
    if path is ULG:  # made from our 201 m/s simulator flight
        assert abs(float(np.mean(airspeed.value)) - 201.2) < 0.5
    else:
        assert 0.0 <= float(np.median(airspeed.value)) < 250.0


def test_missing_values_are_said_and_never_filled_in(tmp_path: Path) -> None:
    """Our simulator's tlog has no autopilot targets: missing, and null (NaN) in the run log."""
    log = read_foreign(SIM_TLOG)
    assert set(log.missing) == {"target airspeed_m_s", "target pitch_rad"}
    run = open_run(write_run_log(log, tmp_path / "sim.mcap"))
    setpoint = run.arrays(channels.SETPOINT.topic)
    assert np.isnan(setpoint["airspeed_m_s"]).all() and np.isnan(setpoint["pitch_rad"]).all()
    assert np.isnan(run.arrays(channels.COMMAND.topic)["elevator_rad"]).all()
    assert json.loads(run.run_metadata["import_missing"])["target pitch_rad"].startswith("no NAV_CONTROLLER_OUTPUT")


def _type_ok(value: object, kinds: object) -> bool:
    allowed = set(kinds) if isinstance(kinds, list) else {kinds}
    checks = {
        "null": value is None,
        "boolean": isinstance(value, bool),
        "string": isinstance(value, str),
        "integer": isinstance(value, int) and not isinstance(value, bool),
        "number": isinstance(value, (int, float)) and not isinstance(value, bool),
        "array": isinstance(value, list),
        "object": isinstance(value, dict),
    }
    return any(checks[k] for k in allowed)


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_import_writes_a_run_log_whose_records_fit_their_schemas(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / f"{kind}.mcap"
    text = _cli(capsys, "log", "import", str(SAMPLES[kind]), "--out", str(out))
    assert f"Wrote {out}" in text
    run = open_run(out)
    assert run.finished and run.run_metadata["import_source"] == SAMPLES[kind].name
    assert run.channel(channels.COMMAND.topic).schema == channels.IMPORTED_COMMAND.schema
    for message in run.iter_messages():
        schema = IMPORTED[message.topic].schema
        if schema is None:
            continue
        payload = message.payload
        assert set(schema["required"]) <= set(payload), (message.topic, payload)
        for key, value in payload.items():
            assert key in schema["properties"], (message.topic, key)
            assert _type_ok(value, schema["properties"][key]["type"]), (message.topic, key, value)


@pytest.mark.parametrize("kind", sorted(SAMPLES))
def test_log_info_reads_each_format(kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    info = json.loads(_cli(capsys, "log", "info", str(SAMPLES[kind]), "--json"))
    counts = {c["topic"]: c["count"] for c in info["channels"]}
    assert info["ticks"] > 100 and counts["/telemetry"] > info["ticks"]
    assert info["import"]["format"] == {"tlog": "tlog", "bin": "dataflash", "ulg": "ulog"}[kind]
    assert (counts["/mavlink/in"] > 0) == (kind == "tlog")
    text = _cli(capsys, "log", "info", str(SAMPLES[kind]))
    assert "imported from" in text and SAMPLES[kind].name in text


def _steps(capsys: pytest.CaptureFixture[str], path: Path) -> list[dict]:
    result = json.loads(_cli(capsys, "analyze", str(path), "--json"))
    assert "plateaus" in result["steps_from"]
    return result["steps"]


def test_analyze_finds_the_ulog_steps(capsys: pytest.CaptureFixture[str]) -> None:
    """sample.ulg is tests/data/sample_run.mcap's flight: airspeed +0.5 m/s at 2 s, pitch +0.02 rad at 12 s."""
    steps = {(s["channel"], round(s["flight_time_s"], 1)): s for s in _steps(capsys, ULG)}
    assert set(steps) == {("airspeed", 2.0), ("pitch", 12.0)}
    assert steps[("airspeed", 2.0)]["to"] - steps[("airspeed", 2.0)]["from"] == pytest.approx(0.5, abs=1e-4)
    assert steps[("pitch", 12.0)]["to"] - steps[("pitch", 12.0)]["from"] == pytest.approx(0.02, abs=1e-5)
    assert steps[("pitch", 12.0)]["measured"]["rise_time_s"] is not None


@pytest.mark.parametrize("path", [BIN, SITL_TLOG])
def test_analyze_finds_the_sitl_pitch_steps(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """fly_sitl.py held RC2 at 1650 then 1350 in FBWA (the last 20 s): two pitch steps of several degrees."""
    steps = _steps(capsys, path)
    late = [s for s in steps if s["channel"] == "pitch" and s["flight_time_s"] > steps[-1]["flight_time_s"] - 15]
    sizes = sorted(s["to"] - s["from"] for s in late)
    assert sizes[0] < -0.1 and sizes[-1] > 0.05, steps


def test_analyze_without_targets_finds_no_steps(capsys: pytest.CaptureFixture[str]) -> None:
    assert _steps(capsys, SIM_TLOG) == []


def test_replay_what_if_reproduces_the_controller_that_flew(
    controller: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The paper's controller on sample.ulg's telemetry commands what it commanded then (logged at 25 Hz: not exact)."""
    result = json.loads(_cli(capsys, "replay", str(ULG), "--controller", str(controller), "--json"))
    assert result["what_if"] and result["rate_hz"] == 50.0 and result["ticks"] == pytest.approx(1500, abs=5)
    by_field = {c["field"]: c for c in result["commands"]}
    assert by_field["elevator_norm"]["rms"] < 0.005
    assert by_field["throttle_norm"]["rms"] < 0.03


@pytest.mark.parametrize("kind", ["tlog", "bin"])
def test_replay_what_if_on_real_ardupilot_logs(kind: str, controller: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The paper's 201 m/s controller on a 20 m/s ArduPlane: it runs, compares, and shows the operating point is far."""
    result = json.loads(_cli(capsys, "replay", str(SAMPLES[kind]), "--controller", str(controller), "--json"))
    airspeed = next(c for c in result["inputs"] if c["input"] == "airspeed")
    assert airspeed["measured_mean"] < 40.0 and airspeed["trim"] == pytest.approx(201.0)
    for command in result["commands"]:
        assert command["compared_ticks"] > 1000 and command["saturated_ticks"] > 0
    text = _cli(capsys, "replay", str(SAMPLES[kind]), "--controller", str(controller))
    assert "open loop" in text


def test_replay_of_a_foreign_log_needs_a_controller(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["replay", str(ULG)]) != 0
    assert "--controller FILE" in capsys.readouterr().err


def test_import_never_overwrites(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ulg.mcap"
    _cli(capsys, "log", "import", str(ULG), "--out", str(out))
    assert main(["log", "import", str(ULG), "--out", str(out)]) != 0
    assert str(out) in capsys.readouterr().err


def test_view_saves_a_recording_of_a_foreign_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ulg.rrd"
    text = _cli(capsys, "view", str(ULG), "--save", str(out))
    assert out.stat().st_size > 10_000 and "rows from" in text


def test_bad_input_names_the_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(LogFormatError, match=r"junk\.tlog"):
        read_foreign(junk)
    with pytest.raises(LogError, match=r"allowed suffixes: \.tlog, \.bin, \.ulg"):
        read_foreign(Path(__file__))


def test_split_frames_of_a_packed_datagram() -> None:
    from pymavlink.dialects.v20 import common

    v2 = common.MAVLink(None, srcSystem=1, srcComponent=1)
    a = v2.heartbeat_encode(1, 3, 0, 0, 4).pack(v2)
    b = v2.attitude_encode(10, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(v2)
    v2.signing.sign_outgoing, v2.signing.secret_key, v2.signing.link_id = True, bytes(32), 0
    signed = v2.vfr_hud_encode(20.0, 19.0, 0, 50, 100.0, 0.0).pack(v2)
    assert len(signed) == 12 + signed[1] + 13
    frames, skipped = split_frames(a + b + signed + b"\x01")
    assert frames == [a, b, signed] and skipped == 1


def _mavlogdump(path: Path) -> list[str]:
    tool = shutil.which("mavlogdump.py") or str(Path(sys.executable).parent / "mavlogdump.py")
    done = subprocess.run([sys.executable, tool, str(path)], capture_output=True, text=True, timeout=120, check=True)
    return done.stdout.splitlines()


def test_exported_tlog_is_read_back_by_mavlogdump(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run_path = ROOT / "tests" / "data" / "sample_run.mcap"
    out = tmp_path / "run.tlog"
    _cli(capsys, "log", "export", str(run_path), "--tlog", str(out))
    lines = _mavlogdump(out)
    seen = {}
    for line in lines:
        kind = line.split(": ", 1)[1].split(" ", 1)[0] if ": " in line else None
        seen[kind] = seen.get(kind, 0) + 1
    run = open_run(run_path)
    frames = [
        f
        for topic in (channels.MAVLINK_IN.topic, channels.MAVLINK_OUT.topic)
        for d in run.arrays(topic)["data"]
        for f in split_frames(d)[0]
    ]
    assert sum(seen.values()) == len(frames)
    msgids = [int.from_bytes(f[7:10], "little") if f[0] == 0xFD else f[5] for f in frames]
    assert seen["ATTITUDE"] == msgids.count(30) > 1000  # ATTITUDE is message 30
    assert seen["HIL_ACTUATOR_CONTROLS"] == msgids.count(93) > 1000
    assert main(["log", "export", str(run_path), "--tlog", str(out)]) != 0  # never overwritten
    assert "refusing to overwrite" in capsys.readouterr().err


def test_export_of_an_imported_tlog_gives_its_frames_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "back.tlog"
    _cli(capsys, "log", "export", str(SIM_TLOG), "--tlog", str(out))
    assert out.read_bytes() == SIM_TLOG.read_bytes()


def test_plateaus_make_one_transition_per_step_and_keep_what_has_none() -> None:
    t = np.arange(0.0, 10.0, 0.1)
    rng = np.random.default_rng(1)
    r = np.where(t < 5.0, 20.0, 25.0) + 1e-3 * rng.standard_normal(len(t))
    held = held_on_plateaus(t, r, band=0.2)
    changes = np.flatnonzero(np.abs(np.diff(held)) > 1e-9)
    assert len(changes) == 1 and held[0] == pytest.approx(20.0, abs=1e-2) and held[-1] == pytest.approx(25.0, abs=1e-2)
    ramp = np.clip(t - 3.0, 0.0, 2.0)  # 0 until 3 s, ramp to 2 by 5 s, then 2
    held = held_on_plateaus(t, ramp, band=0.2)
    changing = np.abs(np.diff(held)) > 1e-9
    assert np.sum(np.diff(changing.astype(int)) == 1) + int(changing[0]) == 1  # one run of change
    wander = np.sin(t * 3.0)  # never within 0.2 for a second: no plateau, kept as logged
    assert np.array_equal(held_on_plateaus(t, wander, band=0.2), wander)


def test_tlog_records_are_the_messages_mavutil_reads() -> None:
    """The record splitter against pymavlink's own .tlog reader: the same messages, types and timestamps."""
    from pymavlink import mavutil

    from logs.foreign.tlog import tlog_records

    records, skipped = tlog_records(SIM_TLOG.read_bytes())
    connection = mavutil.mavlink_connection(str(SIM_TLOG), dialect="ardupilotmega")
    theirs = []
    while (msg := connection.recv_match()) is not None:
        theirs.append((round(msg._timestamp * 1e6), bytes(msg.get_msgbuf())))
    connection.close()
    assert skipped == 0 and [(t, f) for t, f in records] == theirs
