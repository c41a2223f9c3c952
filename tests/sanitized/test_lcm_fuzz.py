"""The live control channel fuzzed (issue 11): 10,000 control datagrams,
random, mutated from valid ones, and valid ones with hostile values, thrown
at a simulator streaming over udpm:// inside a private network namespace,
built against the sanitized libnmrt ($NM_BUILD_DIR: AddressSanitizer +
UBSan, which does not recover); then 500 on the schema channel (which the
simulator reads to find other publishers) and 2,000 raw UDP datagrams in
and out of LCM's own framing. No sanitizer finding, exit 0, every row of
the run written, and the messages seen (counted in the summary)."""
import math
import random
import re
import struct
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "tests" / "live"))
import netns  # noqa: E402

N_MESSAGES = 10_000
SEED = 11
T_END, SAMPLE = 8.0, 1e-3

# Every control is bounded, and any value within the bounds keeps the run
# finite (u only through tanh), so a run that stops is the runtime's fault.
MODEL = """\
model fuzz "Target of the LCM control fuzzer"

param k = 2 1/s     in [0.1, 50]     "rate"
param g = 1 1/s     in [-10, 10]     "input gain"
param h = 2 * g     in [-20, 20]     "derived from g"
param c = 0.5 1/s   in [0, 1]        "delayed feedback"
param T = 20 ms     in [1 ms, 100 ms] "its delay: a live change is refused"

input u = 0

state x = 0
x' = -k * x + g * tanh(u) - c * delay(x, T)

let y = h * x
output x, y, u
"""
NAMES = ["u", "k", "g", "h", "c", "T"]
HOSTILE_NAMES = ["", "x", "U", "uu", "k ", "%s%s%s%n", "%x" * 40, "u\n", "\nerror: fake",
                 "\x1b[2J\x1b[H", "ü", "\u202eu", "日本", "a" * 300, "u\x00k", "\\", "'", "u" * 5000]
HOSTILE_VALUES = [math.nan, -math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, -0.0, 0.0,
                  1e-300, 2.5, -3.0, 0.05, 100.0, 1e100]
HOSTILE_RAMPS = [0.0, -1.0, math.nan, math.inf, 1e300, 1e-300, 0.001, 0.5, 5e-324, -0.0]
IDS = [0, 1, -1, -(2 ** 63), 2 ** 63 - 1, 42]
ACTIONS = [1, 1, 1, 2, 3, 0, -1, 4, 127, -128]
NAME_AT = 8 + 8 + 8 + 1


def encode(action, name: bytes, value, ramp, id, hash8, length=None):
    """nm.control_t's wire format, with the name's bytes and length as given."""
    n = len(name) + 1 if length is None else length
    return (hash8 + struct.pack(">qqb", 0, id, action) + struct.pack(">I", n & 0xFFFFFFFF)
            + name + b"\0" + struct.pack(">dd", value, ramp))


def messages(rng, hash8):
    """N_MESSAGES datagrams: a quarter each random, mutated, hostile values, valid."""
    def valid():
        name = rng.choice(NAMES)
        lo, hi = {"u": (-5, 5), "k": (0.1, 50), "g": (-10, 10), "h": (-20, 20), "c": (0, 1),
                  "T": (1e-3, 0.1)}[name]
        return encode(rng.choice([1, 1, 1, 2]), name.encode(), rng.uniform(lo, hi),
                      rng.choice([0.0, 0.0, 0.01, 0.3]), rng.randrange(1, 10 ** 6), hash8)

    out = []
    for k in range(N_MESSAGES):
        kind = k % 4
        if kind == 0:    # random bytes, a third with the right hash in front
            body = rng.randbytes(rng.choice([0, 1, 7, 8, 30, 44, 45, 46, 60, 200, 1400, 60000]))
            out.append(hash8 + body if rng.random() < 0.33 else body)
        elif kind == 1:  # a valid message mutated
            m = bytearray(valid())
            how = rng.randrange(6)
            if how == 0:
                for _ in range(rng.randint(1, 8)):
                    i = rng.randrange(8, len(m))
                    m[i] ^= 1 << rng.randrange(8)
            elif how == 1:
                m = m[:rng.randrange(len(m))]
            elif how == 2:
                m += rng.randbytes(rng.randint(1, 50))
            elif how == 3:   # the name's length field
                n = len(m) - NAME_AT - 4 - 16
                m[NAME_AT:NAME_AT + 4] = struct.pack(">I", rng.choice(
                    [0, 1, n - 1, n + 1, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFF, 0xFFFFFFFE,
                     rng.getrandbits(32)]))
            elif how == 4:   # the NUL replaced
                m[len(m) - 17] = rng.randrange(1, 256)
            else:            # the bytes of the name or value replaced
                i = rng.randrange(NAME_AT + 4, len(m))
                m[i] = rng.randrange(256)
            out.append(bytes(m))
        elif kind == 2:  # well-formed, hostile values
            name = rng.choice(HOSTILE_NAMES + NAMES).encode()
            out.append(encode(rng.choice(ACTIONS), name, rng.choice(HOSTILE_VALUES),
                              rng.choice(HOSTILE_RAMPS), rng.choice(IDS), hash8))
        else:
            out.append(valid())
    rng.shuffle(out)
    return out


def schema_messages(rng, hash8):
    """500 datagrams for the schema channel: random, and the schema's hash
    with a random instance (another run, as far as anyone can tell) and tail."""
    return [hash8 + rng.randbytes(rng.choice([0, 7, 8, 15, 16, 100])) if k % 2 else
            rng.randbytes(rng.choice([0, 5, 24, 300])) for k in range(500)]


def udp_datagrams(rng, channel):
    """2,000 raw datagrams to the group: random, and LCM's short (LC02) and
    fragment (LC03) headers with hostile sizes, offsets and counts."""
    out = []
    for k in range(2000):
        kind = k % 4
        if kind == 0:
            out.append(rng.randbytes(rng.randrange(0, 1500)))
        elif kind == 1:
            out.append(struct.pack(">II", 0x4C433032, k) + channel
                       + (b"\0" + rng.randbytes(rng.randrange(0, 200)) if rng.random() < 0.7 else b""))
        else:
            size = rng.choice([0, 1, 100, 0x7FFFFFFF, 0xFFFFFFFF, 1 << 24, rng.getrandbits(32)])
            head = struct.pack(">IIIIHH", 0x4C433033, rng.choice([7, rng.getrandbits(32)]), size,
                               rng.choice([0, 1, size, rng.getrandbits(32)]),
                               rng.choice([0, 1, 0xFFFF, rng.getrandbits(16)]),
                               rng.choice([0, 1, 2, 0xFFFF, rng.getrandbits(16)]))
            out.append(head + (channel + b"\0" if rng.random() < 0.7 else b"")
                       + rng.randbytes(rng.randrange(0, 1400)))
    return out


def test_fuzzed_control_channel_under_the_sanitizers(tmp_path):
    why = netns.unavailable()
    if why:
        pytest.skip(why + "; the fuzzer needs one")
    src, exe = tmp_path / "fuzz.nm", tmp_path / "fuzz"
    src.write_text(MODEL)
    b = subprocess.run([sys.executable, "-m", "nmc", "build", str(src), "-o", str(exe)],
                       capture_output=True, text=True)
    assert b.returncode == 0, b.stderr
    assert b"__asan_init" in exe.read_bytes(), f"{exe} is not instrumented: is {netns.BUILD} sanitized?"

    sys.path.insert(0, str(netns.BUILD / "lcm" / "python"))
    import nm
    hash8 = nm.control_t._get_packed_fingerprint()
    rng = random.Random(SEED)
    sent = messages(rng, hash8)
    schemas = schema_messages(rng, nm.schema_t._get_packed_fingerprint())
    out = tmp_path / "run.csv"
    res = netns.session({
        "sims": [[exe, "--t-end", str(T_END), "--sample", "1ms", "--realtime", "--out", out]],
        "wait": ["nm.fuzz"],
        "send": [["nm.fuzz.control", m.hex()] for m in sent]
        + [["nm.fuzz.schema", m.hex()] for m in schemas],
        "udp": [m.hex() for m in udp_datagrams(rng, b"nm.fuzz.control")],
        "rate": 2000}, tmp_path, timeout=300)
    sim = res["sims"][0]
    err = sim["stderr"]
    for finding in ("Sanitizer", "runtime error", "LeakSanitizer"):
        assert finding not in err, err[-5000:]
    assert sim["code"] == 0, err[-5000:]
    rows = [line for line in out.read_text().splitlines()[2:] if line and not line.startswith("#")]
    assert len(rows) == round(T_END / SAMPLE) + 1
    assert all(len(r.split(",")) == 4 and "nan" not in r and "inf" not in r for r in rows)
    summary = re.search(r"live changes: (\d+) applied, (\d+) rejected", err)
    assert summary, err[-3000:]
    applied, rejected = map(int, summary.groups())
    # SCHEMA requests are neither; the rest each one or the other (a ramp
    # counts twice). Allow a few datagrams lost in the namespace.
    schema_requests = sum(1 for m in sent if len(m) > NAME_AT and m[:8] == hash8
                          and m[NAME_AT - 1] == 3)
    assert applied + rejected >= 0.98 * (len(sent) - schema_requests), (applied, rejected)
    assert applied > 1000 and rejected > 5000
    # the fake schemas with 24 bytes or more: other runs, each warned about
    # once, at most 8 remembered
    others = re.search(r"; (\d+) other simulators? on this channel", err)
    assert others and 1 <= int(others.group(1)) <= 8, err[-3000:]
    assert err.count("warning: live: another simulator") == int(others.group(1))
