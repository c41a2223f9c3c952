"""What a simulator's outputs say about themselves: the nm version and the
model hash that produced them (--version, CSV, JSON, the Python API), and
each param and signal in the unit its declaration is written in (--list,
--set messages, equilibrium, JSON), while CSV stays SI."""
import json
import re
from pathlib import Path

import numpy as np
import pytest

import nmc
from conftest import run_sim
from nmc.simulator import Simulator

MODEL = Path(__file__).parent / "models" / "declared_units.nm"
HASH = r"sha256:[0-9a-f]{64}"


@pytest.fixture(scope="module")
def exe(nmc_build):
    return nmc_build(MODEL)


def model_hash(exe) -> str:
    r = run_sim(exe, "--version")
    assert r.code == 0 and r.stderr == "", r.stderr
    m = re.fullmatch(rf"nm (\S+) \(runtime (\S+)\), model declared_units, ({HASH})\n", r.stdout)
    assert m, r.stdout
    assert m.group(1) == m.group(2) == nmc.__version__
    return m.group(3)


def test_every_output_names_the_version_and_the_hash(exe, tmp_path):
    h = model_hash(exe)
    lines = run_sim(exe).stdout.splitlines()
    assert lines[:3] == ["t,V,rate", "# units: s,V,1/s", f"# nm {nmc.__version__}, model declared_units, {h}"]
    provenance = {"nm": nmc.__version__, "runtime": nmc.__version__, "model": "declared_units",
                  "model_hash": h}
    for args in (["equilibrium", "--format", "json"], ["linearise"]):
        r = run_sim(exe, *args)
        assert r.code == 0, r.stderr
        assert json.loads(r.stdout)["provenance"] == provenance
    assert f"\nnm {nmc.__version__} (runtime {nmc.__version__}), model declared_units, {h}\n" \
        in run_sim(exe, "--list").stdout
    sim = Simulator(MODEL)
    assert (sim.version, sim.runtime_version, sim.model_hash) == (nmc.__version__, nmc.__version__, h)
    # .npy's header holds only NumPy's own keys: no provenance there
    out = tmp_path / "run.npy"
    assert run_sim(exe, "--out", str(out)).code == 0
    assert np.load(out)["V"][-1] == pytest.approx(0.003, rel=1e-3)


def test_list_shows_params_and_signals_in_their_declared_units(exe):
    r = run_sim(exe, "--set", "km=2 pps/nA", "--list")
    assert r.code == 0, r.stderr
    for row in ["  name  value  unit    bounds    SI             where                doc",
                "  km    2      pps/nA  [0, 10]   2e+09 1/(s*A)  declared_units.nm:5  static gain",
                "  tau   20     ms      [1, 100]  0.02 s         declared_units.nm:6  membrane time constant",
                "  i0    2      nA      -         2e-09 A        declared_units.nm:7  bias current",
                "  i     nA    A   declared_units.nm:9",
                "  V     state  mV    V   declared_units.nm:10",
                "  rate  let    1/s   -   declared_units.nm:12"]:
        assert f"\n{row}\n" in r.stdout, row


@pytest.mark.parametrize("setting, message", [
    ("tau=2 s", "error: value 2000 of tau is outside its bounds [1, 100] ms"),
    ("tau=0.5", "error: value 500 of tau is outside its bounds [1, 100] ms"),  # bare: SI, 0.5 s
    ("km=11 pps/nA", "error: value 11 of km is outside its bounds [0, 10] pps/nA"),
    ("km=1 V", "error: --set km: 1 V is V (voltage), km needs pps/nA"),
])
def test_set_messages_are_in_the_declared_unit(exe, setting, message):
    r = run_sim(exe, "--set", setting)
    assert r.code == 2 and r.stdout == ""
    assert r.stderr == message + "\n"


def test_equilibrium_shows_si_and_the_declared_unit(exe):
    r = run_sim(exe, "equilibrium")
    assert r.code == 0, r.stderr
    # the rest is V = km i0 * 1 mV s = 3 mV; the warning says so in mV
    assert "V moved from 0 mV to 3 mV (3 times its size)" in r.stderr
    lines = r.stdout.splitlines()
    assert lines[1] == "name,kind,value,unit,declared_value,declared_unit"
    rows = {(c[0], c[1]): c[2:] for c in (line.split(",") for line in lines[2:])}
    assert float(rows["V", "state"][0]) == pytest.approx(0.003, rel=1e-12)
    assert rows["V", "state"][1] == "V" and rows["V", "state"][3] == "mV"
    assert float(rows["V", "state"][2]) == pytest.approx(3.0, rel=1e-12)
    assert rows["i", "input"] == ["0", "A", "0", "nA"]
    r = run_sim(exe, "equilibrium", "--format", "json")
    values = {(v["name"], v["kind"]): v for v in json.loads(r.stdout)["values"]}
    v = values["V", "state"]
    assert v["unit"] == "V" and v["declared"]["unit"] == "mV"
    assert v["value"] == pytest.approx(0.003, rel=1e-12)
    assert v["declared"]["value"] == pytest.approx(3.0, rel=1e-12)
    assert values["rate", "output"]["declared"] == {"value": pytest.approx(3.0), "unit": "1/s"}
    # linearise keeps its matrices SI; the rest's states also in their declared units
    lin = json.loads(run_sim(exe, "linearise").stdout)
    assert lin["x"] == [[pytest.approx(0.003, rel=1e-12)]]
    assert lin["x_declared"] == {"value": [pytest.approx(3.0, rel=1e-12)], "unit": ["mV"]}
    r = run_sim(exe, "equilibrium", "--format", "xml")
    assert r.code == 2 and r.stderr == "error: --format: expected json or csv, got 'xml'\n"


def test_csv_stays_si(exe):
    r = run_sim(exe, "--set", "tau=10 ms")
    names, units, data = r.table()
    assert units == ["s", "V", "1/s"]
    # V(t) = 3 mV (1 - exp(-t / 10 ms)), in volts
    np.testing.assert_allclose(data[:, 1], 0.003 * (1 - np.exp(-data[:, 0] / 0.01)), rtol=1e-4, atol=1e-9)
