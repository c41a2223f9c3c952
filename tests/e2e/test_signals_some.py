"""A sample computes only the lets that its recorded signals need
(signals_some in the generated C; the runtime closes the recorded lets over
the lets they read). Each let recorded alone must read, to the bit, what a
run recording every signal reads: on a chain of lets over delayed look-ups
and a step (signals_some.nm), on arrays of instances with reductions, one
element and pathways (reflex_pool_array.nm) and on the He 2001 muscle, with
exact delays and with Padé filters."""
import re
from pathlib import Path

import pytest

from conftest import BUILD, run_sim

HERE = Path(__file__).parent


def signals(exe) -> list:
    """(name, kind) of each signal row that --list shows; an array's row
    is named with its range, m[0..2].drive."""
    lines = run_sim(exe, "--list").stdout.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("signals ("))
    rows = []
    for line in lines[start + 2:]:
        if not line.strip():
            break
        name, kind = line.split()[:2]
        rows.append((name, kind))
    return rows


def columns(exe, *args) -> dict:
    """Each recorded column of a run as its CSV text (%.17g: equal text is
    an equal double)."""
    r = run_sim(exe, *args, "--out", "-")
    assert r.code == 0, r.stderr
    lines = r.stdout.splitlines()
    names = lines[0].split(",")
    cells = [line.split(",") for line in lines[3:]]
    assert cells, "no rows"
    return {name: [row[k] for row in cells] for k, name in enumerate(names)}


RANGE = re.compile(r"\[0\.\.\d+\]")  # an array's row in --list: m[0..2].drive


def each_let_alone_reads_all(exe, *args, element=1):
    """Record every signal, then each let (an array's: that element) alone:
    the columns agree to the bit. Returns how many lets were checked."""
    rows = signals(exe)
    everything = columns(exe, *args, "--record", ",".join(RANGE.sub("", n) for n, _ in rows))
    lets = [RANGE.sub(f"[{element}]", n) for n, kind in rows if kind in ("let", "output")]
    for name in lets:
        alone = columns(exe, *args, "--record", name)
        assert alone["t"] == everything["t"]
        assert alone[name] == everything[name], name
    return len(lets)


@pytest.fixture(scope="module")
def chain(nmc_build):
    return nmc_build(HERE / "models" / "signals_some.nm")


@pytest.mark.parametrize("mode", [(), ("--delays", "pade:3")], ids=["exact", "pade"])
def test_each_let_of_a_delayed_chain_alone_reads_what_all_signals_read(chain, mode):
    assert each_let_alone_reads_all(chain, *mode) == 5


def test_a_let_read_through_two_lets_is_computed(chain):
    # chain = later^2 + exp(-late), later = late + delay(z, 2 T) + step(t_on, 1):
    # after t_on, later >= 1 and chain > 1 (an uncomputed let would read 0)
    c = columns(chain, "--record", "chain")
    late = [float(t) > 0.35 for t in c["t"]]
    assert all(float(v) > 1.0 for v, after in zip(c["chain"], late) if after)


def test_a_state_alone_is_unchanged(chain):
    assert columns(chain, "--record", "z")["z"] == columns(chain, "--record", "z,chain,last")["z"]


def test_each_let_of_an_array_model_alone_reads_what_all_signals_read(nmc_build):
    exe = nmc_build(HERE / "models" / "reflex_pool_array.nm")
    assert each_let_alone_reads_all(exe, "--t-end", "1.0") > 40
    assert each_let_alone_reads_all(exe, "--t-end", "1.0", element=2) > 40


@pytest.mark.parametrize("mode", [(), ("--delays", "pade:4")], ids=["exact", "pade"])
def test_each_let_of_the_he_muscle_alone_reads_what_all_signals_read(mode):
    exe = BUILD / "models" / "he2001_single"
    assert exe.exists(), f"{exe} was not built"
    assert each_let_alone_reads_all(exe, *mode) > 40
