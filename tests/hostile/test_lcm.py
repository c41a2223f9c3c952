"""Live LCM, hostile and careless (issue 11): control datagrams that are not
what they claim (a name's length of 0xFFFFFFFF, 0, no NUL, names that are
terminal escapes or format strings), a channel name that is a regular
expression, two simulators on one channel, a log that cannot be written,
two outputs in one file. The datagram cases run over udpm:// inside a
private network namespace (tests/live/netns.py)."""
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import BUILD, MODELS, REPO, run

sys.path.insert(0, str(REPO / "tests" / "live"))
sys.path.insert(0, str(BUILD / "lcm" / "python"))
import netns  # noqa: E402
import nm  # noqa: E402  (the generated types)

HE = MODELS / "he2001_single"
# Paced, so that the run is still going when the datagrams arrive.
LIVE = ["--t-end", "2", "--sample", "1ms", "--realtime", "--record", "drive,force"]
NAME_AT = 8 + 8 + 8 + 1   # hash, utime, id, action: then the name's int32 length


def control(name, value=0.0, action=nm.control_t.SET, ramp=0.0, id=1):
    """One nm.control_t as bytes."""
    c = nm.control_t()
    c.name, c.value, c.action, c.ramp, c.id = name, value, action, ramp, id
    return c.encode()


def raw_name(name: bytes, length=None):
    """An nm.control_t whose name is exactly these bytes and whose length
    field says length (default: the truth)."""
    head = control("")[:NAME_AT]
    n = len(name) if length is None else length
    return head + struct.pack(">I", n) + name + struct.pack(">dd", 1e-9, 0.0)


def needs_netns():
    why = netns.unavailable()
    if why:
        pytest.skip(why + "; the udpm tests need one")


def csv_rows(path):
    return [line for line in Path(path).read_text().splitlines()[2:]
            if line and not line.startswith("#")]  # after the units: the provenance row


def test_malformed_control_datagrams_are_rejected_and_the_run_goes_on(tmp_path):
    """Each is reported in one line and as a REJECTED event, the run loses no
    row, and a good control after them still applies; a flood is counted."""
    needs_netns()
    good = control("drive", 5e-9, id=99)
    bad = [
        raw_name(b"drive\0", 0xFFFFFFFF),          # lcm-gen: memcpy of 4 GB to NULL
        raw_name(b"", 0),                          # no room for the NUL
        raw_name(b"drive"),                        # no NUL: a read past the name
        raw_name(b"dr\0ive\0"),                    # a NUL inside
        good[:-3],                                 # truncated
        good + b"xyz",                             # trailing bytes
        b"\x01\x02\x03\x04\x05",                   # not an nm.control_t at all
        control("drive\nerror: injected line"),    # names that would break a line,
        control("\x1b[2J%s%n"),                    # drive a terminal, format a string
        control("drivé"),
        control("drive", float("nan")),
    ]
    flood = [b"\xff" * 64] * 40
    send = [["nm.he2001_single.control", m.hex()] for m in bad + flood + [good]]
    out = tmp_path / "run.csv"
    res = netns.session({"sims": [[HE, *LIVE, "--out", out]], "wait": ["nm.he2001_single"],
                         "send": send, "rate": 500, "listen": "nm.he2001_single"}, tmp_path)
    sim = res["sims"][0]
    assert sim["code"] == 0, sim["stderr"][-3000:]
    assert len(csv_rows(out)) == 2001
    err = sim["stderr"]
    n_bad = len(bad) + len(flood)
    assert f"live changes: 1 applied, {n_bad} rejected" in err
    lines = err.splitlines()
    # one line each for the first 20, one saying the rest are only counted
    assert sum(line.startswith("warning: live input on nm.he2001_single.control: ")
               for line in lines) == 21, err
    assert "further rejected controls are only counted" in err
    for want in ["its name's length is 4294967295 where 6 bytes are left",
                 "its name's length is 0 where 0 bytes are left",
                 "its name is not one NUL-terminated string",
                 "a message of 5 bytes that is not an nm.control_t",
                 "unknown input or param 'drive\\x0aerror: injected line'",
                 "unknown input or param '\\x1b[2J%s%n'",
                 "unknown input or param 'driv\\xc3\\xa9'",
                 "drive = nan is not a finite value"]:
        assert want in err, (want, err)
    assert not any(line.startswith("error: injected") for line in lines)
    assert "live: drive = 5e-09 A at t = " in err
    rejected = [e for e in res["events"] if e["kind"] == nm.event_t.REJECTED]
    assert len(rejected) == n_bad
    assert {e["name"] for e in rejected} >= {"drive\\x0aerror: injected line", "\\x1b[2J%s%n"}
    applied = [e for e in res["events"] if e["kind"] == nm.event_t.APPLIED]
    assert [e["id"] for e in applied] == [99]
    assert float(csv_rows(out)[-1].split(",")[1]) == 5e-9


def test_a_channel_name_is_literal_not_a_pattern(tmp_path):
    """--channel 'a(.b': control on 'a(.b.control' only (LCM would read the
    name as a regular expression: 'a(' does not compile, '.' matches 'X')."""
    needs_netns()
    send = [["a(Xb.control", control("drive", 7e-9, id=1).hex()],
            ["a(.b.control", control("drive", 5e-9, id=2).hex()]]
    out = tmp_path / "run.csv"
    res = netns.session({"sims": [[HE, *LIVE, "--channel", "a(.b", "--out", out]],
                         "wait": ["a(.b"], "send": send, "rate": 50, "listen": "a(.b"}, tmp_path)
    sim = res["sims"][0]
    assert sim["code"] == 0, sim["stderr"]
    assert "live changes: 1 applied, 0 rejected" in sim["stderr"], sim["stderr"]
    assert [e["id"] for e in res["events"] if e["kind"] == nm.event_t.APPLIED] == [2]
    assert float(csv_rows(out)[-1].split(",")[1]) == 5e-9


def test_two_simulators_on_one_channel_are_told_apart_and_warned(tmp_path):
    """Each run has its own instance id (schema, frames, events); each one
    warns, once, on stderr, in a WARNING event and in its summary."""
    needs_netns()
    cmd = [HE, *LIVE, "--channel", "nm.shared"]
    res = netns.session({"sims": [cmd, cmd], "wait": ["nm.shared"], "listen": "nm.shared"},
                        tmp_path)
    instances = set(res["schemas"])
    assert len(instances) == 2 and 0 not in instances, instances
    for sim in res["sims"]:
        assert sim["code"] == 0, sim["stderr"]
        err = sim["stderr"]
        assert err.count("warning: live: another simulator (instance ") == 1, err
        assert "publishes on nm.shared: its frames interleave with these and a control on " \
               "nm.shared.control reaches both; give each run its own --channel" in err
        assert "; 1 other simulator on this channel" in err
    warnings = [e for e in res["events"] if e["kind"] == nm.event_t.WARNING]
    assert sorted(e["instance"] for e in warnings) == sorted(instances)


def test_a_log_that_cannot_be_written_is_an_error_with_its_time(tmp_path):
    r = run([HE, "--t-end", "1", "--lcm-log", "/dev/full"])
    assert r.code == 1, r.stderr
    errors = [line for line in r.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, r.stderr
    assert errors[0].startswith("error: --lcm-log '/dev/full': cannot write at t = ")
    assert errors[0].endswith(" s: No space left on device")
    t = float(errors[0].split("t = ")[1].split(" s:")[0])
    assert 0 < t < 1


@pytest.mark.parametrize("how", ["same path", "hard link", "another spelling", "file provider",
                                 "stdout"])
def test_two_outputs_in_one_file_are_refused_up_front(tmp_path, how):
    """Compared by device and inode when the file exists, by path when not;
    nothing is written, an existing file keeps its contents."""
    f, link = tmp_path / "run.csv", tmp_path / "link.csv"
    if how != "another spelling":   # then neither exists yet: compared by path
        f.write_text("keep\n")
    if how == "hard link":
        os.link(f, link)
    args = {"same path": ["--out", f, "--lcm-log", f],
            "hard link": ["--out", f, "--lcm-log", link],
            "another spelling": ["--out", f, "--lcm-log", tmp_path / "." / "run.csv"],
            "file provider": ["--out", f, "--lcm", f"file://{f}?mode=w"],
            "stdout": ["--out", "-", "--lcm-log", "/dev/stdout"]}[how]
    with open(f, "a") if how == "stdout" else open(os.devnull, "w") as stdout:
        r = subprocess.run([str(a) for a in [HE, "--t-end", "0.1", *args]], stdout=stdout,
                           stderr=subprocess.PIPE, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert "are the same file; give each its own" in r.stderr
    assert r.stderr.count("\n") == 1
    if how == "another spelling":
        assert not f.exists()
    else:
        assert f.read_text() == "keep\n"


def test_a_channel_too_long_for_lcm_is_refused():
    r = run([HE, "--channel", "c" * 56, "--lcm-log", "/dev/null"])
    assert r.code == 2, r.stderr
    assert r.stderr == ("error: channel '" + "c" * 40 + "...' has 56 characters; LCM allows "
                        "63 in a channel name, so with '.control' it can have 55 (--channel NAME)\n")
    assert run([HE, "--t-end", "0.01", "--channel", "c" * 55, "--lcm-log", "/dev/null"]).code == 0


@pytest.mark.parametrize("url", ["bogus://", "udpm", "239.255.76.67:7667"])
def test_an_unknown_provider_is_one_line_of_ours(url):
    # liblcm prints its own "Error: LCM provider ... not found" for these.
    r = run([HE, "--lcm", url, "--t-end", "0.01"])
    assert r.code == 2, r.stderr
    assert r.stderr == (f"error: --lcm: unknown LCM provider in '{url}'; e.g. "
                        "udpm://239.255.76.67:7667?ttl=0, memq://, file:///tmp/run.log?mode=w\n")
