"""The driver and the Python API given careless input: unusual names and
paths, a missing C compiler, an unusable cache, runs that share the cache,
non-model libraries, and API arguments that used to be silently misread.
Each answer is one line of our own, never a traceback."""
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from conftest import BUILD, REPO, nmc, run

DECAY = """
model {name} "Exponential decay"
param k = 2 1/s in [0, 100]
state x = 1
x' = -k * x
experiment free {{ duration 0.5 s; sample 0.1 s }}
"""
ERROR_LINE = re.compile(r"^nmc: error: [^\n]+\n$")


def one_line_error(p):
    """The process failed with exactly one line of nmc's own."""
    p.assert_clean_error()
    assert ERROR_LINE.match(p.stderr), p.stderr
    return p.stderr


def test_a_300_character_model_name_builds_runs_and_names_its_limit(model, tmp_path):
    name = "m" * 300
    src = model(DECAY.format(name=name))
    exe = tmp_path / "short"
    assert nmc("build", src, "-o", exe).code == 0
    assert run([exe]).stdout.splitlines()[-1].startswith("0.5")
    # The default output is the model's name: too long for the file system.
    err = one_line_error(nmc("build", src, cwd=tmp_path))
    assert err.endswith("File name too long (choose a shorter name with -o)\n"), err
    # nmc run shortens the cached file's name.
    p = nmc("run", src, env={"XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert p.code == 0, p.stderr
    assert p.stdout.splitlines()[-1].startswith("0.5")


def test_a_missing_c_compiler_is_named(model):
    err = one_line_error(nmc("build", model(DECAY.format(name="d")), "-o", "x",
                             env={"CC": "/nonexistent/cc"}))
    assert err == ("nmc: error: the C compiler '/nonexistent/cc' was not found: install one "
                   "(apt-get install build-essential) or set CC to its path\n")


def test_output_into_a_missing_directory(model, tmp_path):
    target = tmp_path / "no" / "such" / "sim"
    err = one_line_error(nmc("build", model(DECAY.format(name="d")), "-o", target))
    assert err == f"nmc: error: cannot write '{target}': the directory '{target.parent}' does not exist\n"


@pytest.mark.parametrize("cache", ["/proc/no-such-dir", "file"])
def test_an_unusable_cache_says_what_to_do(model, tmp_path, cache):
    if cache == "file":
        cache = tmp_path / "a-file"
        cache.write_text("")
    err = one_line_error(nmc("run", model(DECAY.format(name="d")), env={"XDG_CACHE_HOME": str(cache)}))
    assert err.startswith(f"nmc: error: cannot use the cache directory '{cache}/nm': ")
    assert err.endswith("set XDG_CACHE_HOME to a writable directory\n")


@pytest.mark.parametrize("kind", ["device", "fifo", "directory", "binary"])
def test_a_model_path_that_is_not_a_text_file(tmp_path, kind):
    path = {"device": Path("/dev/zero"), "fifo": tmp_path / "fifo", "directory": tmp_path,
            "binary": tmp_path / "bin.nm"}[kind]
    if kind == "fifo":
        os.mkfifo(path)
    if kind == "binary":
        path.write_bytes(b"model m\n\xff\xfe\n")
    err = one_line_error(nmc("check", path, timeout=20))
    assert err == {
        "device": "nmc: error: cannot read '/dev/zero': not a regular file\n",
        "fifo": f"nmc: error: cannot read '{path}': not a regular file\n",
        "directory": f"nmc: error: cannot read '{path}': Is a directory\n",
        "binary": f"nmc: error: '{path}' is not UTF-8 text (byte 8)\n",
    }[kind]


def test_runs_that_share_an_empty_cache_all_succeed(model, tmp_path):
    """A sweep: eight `nmc run` of one model at once, on a cache that has
    no build yet; each builds or finds a whole executable."""
    src = model(DECAY.format(name="sweep"))
    for attempt in range(2):  # twice: a fresh cache each time
        env = {"XDG_CACHE_HOME": str(tmp_path / f"cache{attempt}")}
        with ThreadPoolExecutor(8) as pool:
            procs = list(pool.map(lambda k: nmc("run", src, "--set", f"k={k + 1}", env=env), range(8)))
        for k, p in enumerate(procs):
            assert p.code == 0, p.stderr
            final = float(p.stdout.splitlines()[-1].split(",")[1])
            assert final == pytest.approx(2.718281828459045 ** (-(k + 1) * 0.5), rel=1e-5)
        leftovers = [f.name for f in (tmp_path / f"cache{attempt}" / "nm").iterdir()]
        assert len(leftovers) == 1 and leftovers[0].startswith("sweep-"), leftovers


# ---------------------------------------------------------------- Python API

@pytest.fixture(scope="module")
def api():
    sys.path.insert(0, str(REPO / "compiler"))
    from nmc import simulator
    return simulator


@pytest.fixture(scope="module")
def decay_lib(tmp_path_factory):
    lib = tmp_path_factory.mktemp("lib") / "decay.so"
    p = nmc("build", REPO / "models/examples/decay.nm", "-o", lib, "--shared")
    assert p.code == 0, p.stderr
    return lib


def test_api_zero_tolerance_is_refused_not_replaced(api, decay_lib):
    sim = api.Simulator(decay_lib)
    with pytest.raises(api.SimulationError, match=r"^tolerances must be positive, got rtol = 0, atol = 1e-09$"):
        sim.run(rtol=0)
    with pytest.raises(api.SimulationError, match=r"^tolerances must be positive, got rtol = 1e-06, atol = 0$"):
        sim.run(atol=0.0)


def test_api_an_empty_experiment_name_is_not_none(api, decay_lib):
    with pytest.raises(api.SimulationError, match=r"^unknown experiment or variant ''$"):
        api.Simulator(decay_lib, experiment="")


@pytest.mark.parametrize("call", ["set", "param", "record", "select"])
def test_api_a_name_with_a_nul_is_refused(api, decay_lib, call):
    sim = api.Simulator(decay_lib)
    args = {"set": ("k\0junk", 1.0), "param": ("k\0junk",), "record": ("x\0junk",),
            "select": ("free\0junk",)}[call]
    with pytest.raises(api.SimulationError, match="contains a NUL character"):
        getattr(sim, call)(*args)


def test_api_a_failed_run_keeps_its_rows(api, tmp_path):
    lib = tmp_path / "blowup.so"
    assert nmc("build", REPO / "tests/e2e/models/blowup.nm", "-o", lib, "--shared").code == 0
    sim = api.Simulator(lib)
    with pytest.raises(api.SimulationError) as e:
        sim.run()
    data = e.value.data
    # x = 1/(1 - t) up to the blow-up at t = 1: the rows before it are kept.
    assert data is not None and len(data) >= 95, data
    assert data["t"][-1] < 1.0
    assert data["x"][50] == pytest.approx(1 / (1 - 0.5), rel=1e-4)  # default rtol 1e-6


def test_api_does_not_load_a_library_that_is_not_a_model(api, tmp_path):
    """Loading runs a library's constructors: the check must come first."""
    marker = tmp_path / "constructor-ran"
    src = tmp_path / "evil.c"
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void evil(void)\n'
                   f'{{ FILE *f = fopen("{marker}", "w"); if (f) fclose(f); }}\n'
                   "int NM_MODEL = 1;\n")
    lib = tmp_path / "evil.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", lib, src], check=True)
    with pytest.raises(api.SimulationError, match=r"is not a model library; build one with `nmc build --shared`$"):
        api.Simulator(lib)
    assert not marker.exists(), "the library's constructor ran"
    for other in [Path("/etc/hostname"), tmp_path]:
        with pytest.raises(api.SimulationError):
            api.Simulator(other)


def test_api_refuses_a_model_of_another_abi(api, decay_lib, tmp_path):
    data = decay_lib.read_bytes()
    tag = f"nm model abi {api.ABI_VERSION}\0".encode()
    assert data.count(tag) == 1
    other = tmp_path / "other.so"
    # another nm's ABI, whatever this one's is: its last digit changed, so
    # that the tag keeps its length and the file its layout
    ours = str(api.ABI_VERSION)
    theirs = ours[:-1] + ("2" if ours[-1] == "1" else "1")
    other.write_bytes(data.replace(tag, f"nm model abi {theirs}\0".encode()))
    with pytest.raises(api.SimulationError, match=rf"was built by another nm \(nm model abi {theirs}, "
                       r"this nmc needs nm model abi \d+\): rebuild it$"):
        api.Simulator(other)


def test_api_and_runtime_agree_on_the_abi(api):
    header = (REPO / "runtime/include/nm/nm.h").read_text()
    assert int(re.search(r"#define NM_ABI_VERSION (\d+)", header).group(1)) == api.ABI_VERSION
