"""Live streaming over LCM, end to end: event logs (--lcm-log, file://) read
back by Python lcm.EventLog and by lcm-logplayer, the CLI's flags and their
errors, real-time pacing, nm-monitor on a log, and a udpm:// session inside a
private network namespace (ns_session.py): no traffic leaves the machine."""
import json
import os
import re
import sys
import time

import lcm
import pytest

from conftest import BUILD, MONITOR, REPO, exe, read_csv, run
import netns
import nm  # the generated types (build/lcm/python)
import nmc

HE = "he2001_single"


def frames_of(log_path, channel):
    """Every (event, decoded frame) on channel, in log order."""
    out = []
    for ev in lcm.EventLog(str(log_path), "r"):
        if ev.channel == channel:
            out.append((ev, nm.frame_t.decode(ev.data)))
    return out


def test_log_equals_csv_at_1khz_for_10s(tmp_path):
    log, csv = tmp_path / "run.lcmlog", tmp_path / "run.csv"
    r = run(exe(HE), "--t-end", "10", "--sample", "1ms", "--lcm-log", log, "--out", csv)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ""
    names, rows = read_csv(csv)
    frames = frames_of(log, "nm." + HE)
    assert len(frames) == len(rows) == 10001
    # no gaps, stamped in simulation time, values bit-identical to the CSV
    assert [f.seq for _, f in frames] == list(range(10001))
    for (ev, f), row in zip(frames, rows):
        assert ev.timestamp == round(f.t * 1e6) == f.utime
        assert (f.t, *f.values) == row
    # the schema labels the frames without the model
    schemas = [nm.schema_t.decode(ev.data) for ev in lcm.EventLog(str(log), "r")
               if ev.channel == f"nm.{HE}.schema"]
    assert len(schemas) >= 10  # at start and every simulated second
    s = schemas[0]
    assert s.model == HE and ["t", *s.names] == names
    assert s.nm_version == nmc.__version__ and re.fullmatch(r"sha256:[0-9a-f]{64}", s.model_hash)
    assert s.units == ["1/s", "1/s", "m", "N"]
    assert s.schema_id == frames[0][1].schema_id
    assert s.rate == pytest.approx(1000.0)
    controls = dict(zip(s.control_names, s.control_kinds))
    assert controls["drive"] == "input" and controls["m.Ia.gain"] == "param"
    events = [nm.event_t.decode(ev.data) for ev in lcm.EventLog(str(log), "r")
              if ev.channel == f"nm.{HE}.event"]
    assert [e.kind for e in events] == [nm.event_t.START, nm.event_t.END]


def test_file_provider_and_logplayer_round_trip(tmp_path):
    """--lcm file://... writes a log (wall-clock stamps); lcm-logplayer plays
    our --lcm-log into another file:// log, which reads back the same."""
    live, csv = tmp_path / "live.lcmlog", tmp_path / "run.csv"
    r = run(exe("oscillator"), "--t-end", "2", "--sample", "1ms", "--lcm", f"file://{live}?mode=w",
            "--out", csv)
    assert r.returncode == 0, r.stderr
    _, rows = read_csv(csv)
    frames = frames_of(live, "nm.oscillator")
    assert [(f.t, *f.values) for _, f in frames] == rows
    assert all(abs(ev.timestamp / 1e6 - time.time()) < 600 for ev, _ in frames)  # wall clock

    simlog, replayed = tmp_path / "sim.lcmlog", tmp_path / "replayed.lcmlog"
    assert run(exe("oscillator"), "--t-end", "2", "--sample", "1ms", "--lcm-log", simlog).returncode == 0
    r = run("lcm-logplayer", "--speed=20", f"--lcm-url=file://{replayed}?mode=w", simlog)
    assert r.returncode == 0, r.stderr
    a = [(f.seq, f.t, f.values) for _, f in frames_of(simlog, "nm.oscillator")]
    b = [(f.seq, f.t, f.values) for _, f in frames_of(replayed, "nm.oscillator")]
    assert len(a) == 2001 and a == b


def test_monitor_replays_a_log_and_renders_png(tmp_path):
    log = tmp_path / "run.lcmlog"
    assert run(exe(HE), "--t-end", "10", "--sample", "1ms", "--lcm-log", log).returncode == 0
    png, summary, csv = tmp_path / "m.png", tmp_path / "m.json", tmp_path / "m.csv"
    r = run(sys.executable, MONITOR, "--log", log, "--png", png, "--duration", "5", "--plot",
            "force,rate", "--summary", summary, "--csv", csv, env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 10000
    s = json.loads(summary.read_text())
    assert s["channel"] == f"nm.{HE}" and s["frames"] == 10001 and s["dropped"] == 0 and s["ended"]
    assert s["names"] == ["rate", "spindle_rate", "length", "force"]
    # the table shows name, unit, value, rate and dropped
    r = run(sys.executable, MONITOR, "--log", log, env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    assert r.returncode == 0, r.stderr
    last = r.stdout.strip().split("\n\n")[-1]
    assert "name" in last and "dropped" in last and "force" in last and " N " in last


@pytest.mark.parametrize("what, why", [("missing.lcmlog", "no such file"), (".", "it is not a file")])
def test_monitor_refuses_a_log_it_cannot_read(tmp_path, what, why):
    path = tmp_path / what
    r = run(sys.executable, MONITOR, "--log", path, env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    assert r.returncode == 1
    assert r.stderr == f"nm-monitor: error: cannot read the log '{path}': {why}\n"


def test_lcm_rate_decimates_independently_of_sample(tmp_path):
    log, csv = tmp_path / "run.lcmlog", tmp_path / "run.csv"
    r = run(exe(HE), "--t-end", "1", "--sample", "10ms", "--lcm-rate", "1000", "--lcm-log", log,
            "--out", csv)
    assert r.returncode == 0, r.stderr
    _, rows = read_csv(csv)
    frames = [f for _, f in frames_of(log, "nm." + HE)]
    assert len(rows) == 101 and len(frames) == 1001
    by_t = {round(f.t, 9): f.values for f in frames}
    for row in rows:
        assert by_t[round(row[0], 9)] == pytest.approx(row[1:], rel=1e-6, abs=1e-12)
    r = run(exe(HE), "--t-end", "1", "--sample", "1ms", "--lcm-rate", "100", "--lcm-log", log)
    assert r.returncode == 0 and len(frames_of(log, "nm." + HE)) == 101


@pytest.mark.parametrize("args, message", [
    (["--lcm", "nosuch://x"], "unknown LCM provider in 'nosuch://x'"),
    (["--lcm", "udpm://not-an-ip:1"], "cannot create an LCM provider"),
    (["--lcm-log", "/nonexistent/dir/x.lcmlog"], "--lcm-log: cannot open '/nonexistent/dir/x.lcmlog'"),
    (["--lcm-log", "/dev/null", "--lcm-rate", "300", "--sample", "1ms"], "must be whole multiples"),
    (["--lcm-log", "/dev/null", "--lcm-rate", "fast"], "--lcm-rate: expected a positive number"),
    (["--realtime", "-2"], "--realtime: expected a positive number, got '-2'"),
    (["--lcm-rate", "100"], "--lcm-rate needs --lcm URL or --lcm-log FILE"),
])
def test_bad_live_flags_exit_2_before_simulating(args, message):
    r = run(exe(HE), *args)
    assert r.returncode == 2, r.stderr
    assert message in r.stderr
    assert r.stdout == ""


def test_realtime_keeps_pace_and_reports_overruns(tmp_path):
    t0 = time.monotonic()
    r = run(exe(HE), "--t-end", "1", "--sample", "1ms", "--realtime", "--lcm-log", tmp_path / "a.lcmlog")
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr
    assert 1.0 <= wall < 1.3  # 1 s simulated, paced; the process's start-up is the rest
    assert "realtime x1:" in r.stderr
    # factor 2 through the CSV path only (no LCM): paced CSV on stdout
    t0 = time.monotonic()
    r = run(exe(HE), "--t-end", "1", "--sample", "10ms", "--realtime", "2")
    assert r.returncode == 0 and 0.5 <= time.monotonic() - t0 < 0.8
    assert len(r.stdout.splitlines()) == 3 + 101  # header, units, provenance, rows
    # an impossible factor: overruns counted, in the summary and in the stream
    log = tmp_path / "b.lcmlog"
    r = run(exe(HE), "--t-end", "10", "--sample", "1ms", "--realtime=1e6", "--lcm-log", log)
    assert r.returncode == 0, r.stderr
    frames = [f for _, f in frames_of(log, "nm." + HE)]
    assert frames[-1].overruns > 100 and frames[-1].lag > 1e-3
    assert f"{frames[-1].overruns} overruns" in r.stderr


def test_udpm_session_in_a_private_network_namespace(tmp_path):
    """Simulator, nm-monitor and lcm-logger over udpm:// on lo of a namespace
    this test creates: no gaps at 1 kHz for 10 s, values equal to the CSV, a
    live input changes the trajectory, logplayer replays to the monitor."""
    why = netns.unavailable()
    if why:
        pytest.skip(why + "; the udpm test needs one")
    r = netns.in_netns([sys.executable, REPO / "tests" / "live" / "ns_session.py", tmp_path])
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((tmp_path / "result.json").read_text())
    # 1: 10 s at 1 kHz at real time, no gaps at the monitor; values as in the CSV
    assert res["a"]["monitor"]["frames"] == 10001, res["a"]
    assert res["a"]["monitor"]["dropped"] == 0 and res["a"]["monitor"]["gaps"] == 0
    assert res["a"]["equal_to_csv"]
    # lcm-logger is a third-party UDP receiver: on a busy machine it loses a
    # short burst now and then (3-12 datagrams of 10,001 in 7 of 41 loaded
    # runs, and once in CI) while nm-monitor above got every frame. What it
    # does log must be the run's own rows, first to last.
    a = res["a"]
    assert a["logger_frames"] >= 0.99 * 10001, a
    assert a["logger_first_last"] == [0.0, 10.0] and a["logger_equal_to_csv"], a
    # 2: drive set live: echoed, and the trajectory departs from the unperturbed run
    b = res["b"]
    assert b["applied"], b
    assert b["drive_after"] == pytest.approx(12e-9)
    assert b["t_change"] is not None and 0.2 < b["t_change"] < 1.9
    assert b["force_differs_after_change"] and b["force_equal_before_change"]
    # 3: lcm-logplayer replays a log onto the network, the monitor gets it all
    assert res["c"]["frames"] == 2001 and res["c"]["dropped"] == 0


def test_monitor_follows_one_run_of_two_on_a_channel(tmp_path):
    """Two runs' messages on one channel, interleaved in one log: nm-monitor
    follows the first instance it sees and counts the other's."""
    logs = [tmp_path / "a.lcmlog", tmp_path / "b.lcmlog"]
    for log in logs:
        r = run(exe(HE), "--t-end", "1", "--sample", "1ms", "--channel", "nm.shared",
                "--lcm", f"file://{log}?mode=w")
        assert r.returncode == 0, r.stderr
    events = [(e.timestamp, k, e.channel, e.data) for k, log in enumerate(logs)
              for e in lcm.EventLog(str(log), "r")]
    merged = lcm.EventLog(str(tmp_path / "both.lcmlog"), "w", overwrite=True)
    for utime, _, channel, data in sorted(events, key=lambda e: (e[0], e[1])):
        merged.write_event(utime, channel, data)
    merged.close()
    summary = tmp_path / "s.json"
    r = run(sys.executable, MONITOR, "--log", tmp_path / "both.lcmlog", "--summary", summary,
            "--quiet", env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    assert r.returncode == 0, r.stderr
    s = json.loads(summary.read_text())
    assert s["frames"] == 1001 and s["dropped"] == 0 and s["reordered"] == 0, s
    assert len(s["other_instances"]) == 1 and s["instance"] not in s["other_instances"]
    assert s["foreign"] >= 1001  # the other run's frames, schema and events
    assert r.stderr.count("nm-monitor: another simulator (instance ") == 1, r.stderr


def test_monitor_shows_control_characters_from_the_network_escaped(tmp_path):
    """An event text from whoever publishes on the channel cannot move the
    cursor or recolour the terminal: its control characters are shown."""
    log = tmp_path / "run.lcmlog"
    assert run(exe(HE), "--t-end", "0.1", "--sample", "1ms", "--lcm-log", log).returncode == 0
    events = [(e.timestamp, e.channel, e.data) for e in lcm.EventLog(str(log), "r")]
    hostile = nm.event_t()
    hostile.kind, hostile.text, hostile.name = nm.event_t.WARNING, "\x1b[2J\x1b[31mred\x07", ""
    hostile.utime = events[-1][0] + 1  # instance 0, as the --lcm-log run's own
    out = lcm.EventLog(str(tmp_path / "hostile.lcmlog"), "w", overwrite=True)
    for utime, channel, data in events + [(hostile.utime, f"nm.{HE}.event", hostile.encode())]:
        out.write_event(utime, channel, data)
    out.close()
    r = run(sys.executable, MONITOR, "--log", tmp_path / "hostile.lcmlog",
            env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    assert r.returncode == 0, r.stderr
    assert "\x1b" not in r.stdout and "\x07" not in r.stdout
    assert "event: \\x1b[2J\\x1b[31mred\\x07" in r.stdout
