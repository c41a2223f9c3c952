"""Arrays of instances end to end: an array equals the same instances
written out one by one, and the simulator's flags reach its elements.

reflex_pool_array.nm has two arrays of three He 2001 reflex muscles, with a
graded argument (index, count), a connection into one element, a pathway
from array to array (a delay per element), a delayed single value broadcast
into an array, and reductions (sum, max) driving a state; reflex_pool_unrolled.nm
is the same model with six instances."""
import re
import subprocess

import numpy as np
import pytest

from conftest import BUILD, REPO, run_sim

MODELS = REPO / "tests" / "e2e" / "models"
PAIRS = [("m[0].force", "m0.force"), ("m[1].force", "m1.force"), ("m[2].force", "m2.force"),
         ("n[0].rate", "n0.rate"), ("n[1].rate", "n1.rate"), ("n[2].rate", "n2.rate"),
         ("total", "total"), ("top", "top"), ("first", "first"), ("y", "y")]


@pytest.fixture(scope="module")
def exes(nmc_build):
    return nmc_build(MODELS / "reflex_pool_array.nm"), nmc_build(MODELS / "reflex_pool_unrolled.nm")


def _columns(run):
    assert run.code == 0, run.stderr
    names, _, data = run.table()
    return {n: data[:, i] for i, n in enumerate(names)}


def test_an_array_equals_its_instances_written_out(exes):
    # Arrays have no derived Jacobian yet: the written-out pool takes
    # differences too, so that both solve the same way.
    array, unrolled = (_columns(run_sim(e, "--jacobian", "differences")) for e in exes)
    assert len(array["t"]) == 1501
    for a, u in PAIRS:
        # The issue asks for 1e-10, here of each signal's peak: the states
        # lie in the written-out order, so the solver takes the same steps;
        # the right-hand sides round differently (measured up to 1.5e-11 of
        # the peak, in y, which crosses 0; it was 1e-10 of the sample, which
        # y near 0 exceeded once steps passed the delays).
        peak = np.abs(unrolled[u]).max()
        assert np.all(np.abs(array[a] - unrolled[u]) <= 1e-10 * peak), a
    # the pool responded: the ramp stretched it, the step of drive raised it
    assert array["total"][-1] > array["total"][400] + 1.0


def test_linear_analysis_of_an_array_equals_its_instances(exes):
    """Eigenvalues with Padé delays (a Padé filter per element's delay):
    the same spectrum, the states in another order. Each eigenvalue is
    paired with its nearest match, not by sorting: the identical elements
    give repeated conjugate pairs whose real parts differ in the last digit,
    so a sort by real part can pair a value with its partner's conjugate."""
    from scipy.optimize import linear_sum_assignment
    eig = []
    for e in exes:
        r = run_sim(e, "eig", "--delays", "pade:3")
        assert r.code == 0, r.stderr
        rows = [line.split(",") for line in r.stdout.splitlines()
                if line and not line.startswith("#")][1:]
        eig.append(np.array([complex(float(re), float(im)) for re, im, *_ in rows]))
    assert len(eig[0]) == len(eig[1]) > 100
    miss = np.abs(eig[0][:, None] - eig[1][None, :])
    i, j = linear_sum_assignment(miss)
    for a, b in zip(eig[0][i], eig[1][j]):
        assert abs(a - b) <= 1e-6 * max(1.0, abs(b)), (a, b)


def test_set_reaches_every_element_or_one(exes):
    exe = exes[0]
    every = _columns(run_sim(exe, "--t-end", "0.3", "--set", "m.ia_gain=0.03nA/pps", "--record", "m.rate"))
    one = _columns(run_sim(exe, "--t-end", "0.3", "--set", "m[2].ia_gain=0.03nA/pps", "--record", "m.rate"))
    base = _columns(run_sim(exe, "--t-end", "0.3", "--record", "m.rate"))
    assert list(every) == ["t", "m[0].rate", "m[1].rate", "m[2].rate"]
    # The Ia gain raises the rate; m[0]'s default is 0.02 nA/pps, m[2]'s
    # 0.02 * (1 + 2/3). One element's change moves the others only through
    # the solver's shared steps (within its tolerance).
    def moved(a, b):
        return abs(a["m[0].rate"][-1] - b["m[0].rate"][-1]), abs(a["m[2].rate"][-1] - b["m[2].rate"][-1])
    assert min(moved(every, base)) > 0.05          # pps: both elements changed
    m0, m2 = moved(one, base)
    assert m0 < 1e-6 * base["m[0].rate"][-1] and m2 > 0.05
    np.testing.assert_allclose(one["m[2].rate"], every["m[2].rate"], rtol=1e-5)


def test_list_shows_an_array_once(exes):
    r = run_sim(exes[0], "--list")
    assert r.code == 0, r.stderr
    rows = [re.split(r"\s{2,}", line.strip()) for line in r.stdout.splitlines()]
    gain = next(x for x in rows if x and x[0] == "m[0..2].ia_gain")
    # in the unit reflex_muscle declares it in (every element's row has it), SI beside
    assert gain[1:5] == ["0.02..0.0333333", "nA/pps", "-", "2e-11..3.33333e-11 s*A"]
    assert not any(x and x[0].startswith("m[1]") for x in rows)
    assert "pathway X [3, one per instance]" in r.stdout


def test_bad_element_names_are_refused(exes):
    r = run_sim(exes[0], "--set", "m[3].ia_gain=1")
    assert r.code == 2
    assert r.stderr.startswith("error: unknown param 'm[3].ia_gain'")
    r = run_sim(exes[0], "--record", "m.nothing")
    assert r.code == 2 and "unknown signal 'm.nothing'" in r.stderr


def test_lets_on_the_heap_give_the_same_run(tmp_path, monkeypatch):
    """Past HEAP_LETS lets the generated functions keep them on the heap (a
    stack could not hold a large pool's); the run is the same either way."""
    from nmc import emit_c as emit
    from nmc.build import build, c_compiler, runtime_link_flags
    from nmc.pipeline import compile_to_c

    monkeypatch.setenv("NM_BUILD_DIR", str(BUILD))
    text = (MODELS / "reflex_pool_array.nm").read_text()
    stack_c = compile_to_c(text, str(MODELS / "reflex_pool_array.nm"))[1]
    monkeypatch.setattr(emit, "HEAP_LETS", 0)
    heap_c = compile_to_c(text, str(MODELS / "reflex_pool_array.nm"))[1]
    assert "malloc" in heap_c and "malloc" not in stack_c
    runs = []
    for name, c in (("stack", stack_c), ("heap", heap_c)):
        runs.append(run_sim(build(c, tmp_path / name), "--t-end", "0.5").stdout)
    # the same rows; the provenance rows differ in the hash only (other C)
    stack, heap = (r.splitlines() for r in runs)
    assert stack[:2] + stack[3:] == heap[:2] + heap[3:] and len(stack) == 504
    assert re.sub("sha256:.*", "", stack[2]) == re.sub("sha256:.*", "", heap[2]) and stack[2] != heap[2]
    # and the heap's C compiles without a warning
    (tmp_path / "heap.c").write_text(heap_c)
    cflags = [f for f in runtime_link_flags() if f.startswith("-I")]
    proc = subprocess.run(c_compiler() + ["-std=c99", "-Wall", "-Wextra", "-Werror", "-fsyntax-only",
                                          str(tmp_path / "heap.c")] + cflags,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_the_python_api_reads_and_sets_arrays():
    from nmc.simulator import SimulationError, Simulator
    sim = Simulator(MODELS / "reflex_pool_array.nm")
    assert sim.param("n.ia_gain") == pytest.approx(2e-11)  # one value for all
    assert sim.param("m[2].ia_gain") == pytest.approx(0.02e-9 * (1 + 2 / 3))
    with pytest.raises(SimulationError, match=r"^unknown param 'm.ia_gain', or an array whose "
                                              r"elements differ \(name one, as in pool\[3\].thr\)$"):
        sim.param("m.ia_gain")
    sim.set("m.ia_gain", 3e-11)
    assert sim.param("m.ia_gain") == 3e-11
    sim.linsol("dense")  # auto would take KLU at 92 states
    data = sim.run(t_end=0.05)
    assert [n for n in data.dtype.names if n.startswith("m[")] == ["m[0].force", "m[1].force",
                                                                  "m[2].force"]
    dense = sim.stats()
    sim.linsol("klu")
    sparse = sim.run(t_end=0.05)
    np.testing.assert_allclose(sparse["total"], data["total"], rtol=1e-5)
    klu = sim.stats()
    assert (dense["sparse"], klu["sparse"]) == (0, 1)
    # the muscles are alike: a colour per state of one muscle and the
    # shared mass's two, whatever their number (92 states here)
    assert 13 <= klu["colours"] <= 30
    for st in (dense, klu):
        assert st["steps"] > 10 and st["rhs"] >= st["steps"] and st["jac"] >= 1
        assert 0 <= st["t_linear"] <= st["t_run"]
    # a Jacobian costs a right-hand side per state dense, one per colour sparse
    assert dense["jac_rhs"] == 92 * dense["jac"] and klu["jac_rhs"] == klu["colours"] * klu["jac"]
    # the same Newton iteration: about as many steps, no more convergence
    # failures (a KLU matrix that lost its pattern is the identity, and
    # converges worse)
    sim.linsol("dense")
    sim.run()
    d = sim.stats()
    sim.linsol("klu")
    sim.run()
    k = sim.stats()
    assert abs(k["steps"] - d["steps"]) <= 0.05 * d["steps"] and k["conv_fails"] <= d["conv_fails"]
    with pytest.raises(SimulationError, match=r"^linsol: expected auto, dense or klu, got 'lu'$"):
        sim.linsol("lu")


def test_the_sparse_solver_runs_an_array_as_the_dense_one(exes):
    """--linsol klu (the Jacobian's pattern from what each derivative reads,
    coloured differences, KLU) against dense LU, both against a tight run."""
    runs = {k: _columns(run_sim(exes[0], "--linsol", k)) for k in ("dense", "klu")}
    tight = _columns(run_sim(exes[0], "--linsol", "klu", "--rtol", "1e-10", "--atol", "1e-12"))
    for name in ("total", "first", "m[2].force", "n[1].rate"):
        peak = np.max(np.abs(tight[name]))
        errors = {k: np.max(np.abs(r[name] - tight[name])) / peak for k, r in runs.items()}
        assert errors["klu"] < 1e-4 and errors["klu"] < 10 * errors["dense"] + 1e-7, (name, errors)


def test_the_sparse_solver_refuses_what_it_cannot_do(exes):
    r = run_sim(exes[0], "--linsol", "klu", "--delays", "pade:3", "--t-end", "0.1")
    assert r.code == 2
    assert r.stderr.strip() == ("error: --linsol klu: the Padé states' Jacobian pattern is not "
                                "known (the model has no derived Jacobian); use exact delays")
    r = run_sim(exes[0], "--linsol", "sparse")
    assert (r.code, r.stderr.strip()) == (2, "error: --linsol: expected auto, dense or klu, "
                                             "got 'sparse'")


def test_stats_say_what_the_solver_did(exes):
    import re
    for kind in ("auto", "differences"):
        r = run_sim(exes[1], "--stats", "--linsol", "dense", "--t-end", "0.3", "--jacobian", kind)
        assert r.code == 0, r.stderr
        m = re.fullmatch(r"stats: (\d+) steps, (\d+) right-hand sides \+ (\d+) for (\d+) Jacobians "
                         r"\((derived|by differences)\), (\d+) error-test failures, (\d+) convergence "
                         r"failures, (\d+) linear-solver setups, (\d+) restarts; dense LU: \S+ s of the "
                         r"run's \S+ s \(CVODE BDF; (\d+) steps taken back for their delayed values\)",
                         r.stderr.strip())
        assert m, r.stderr
        steps, rhs, jac_rhs, jac = (int(m.group(k)) for k in (1, 2, 3, 4))
        assert steps > 10 and rhs >= steps and jac > 0
        # the written-out pool has a derived Jacobian; differences take a
        # right-hand side per state (92) for each
        assert (m.group(5), jac_rhs) == (("derived", 0) if kind == "auto" else ("by differences", 92 * jac))
    r = run_sim(exes[0], "--stats", "--linsol", "klu", "--t-end", "0.3")
    assert "Jacobians (by differences)" in r.stderr and "KLU, the Jacobian in " in r.stderr and r.code == 0


def test_the_rest_with_klu_is_the_rest_with_dense_lu(exes):
    """KINSOL's Newton with the sparse Jacobian (--linsol klu) finds the
    same equilibrium as with dense LU."""
    rest = {}
    for k in ("dense", "klu"):
        r = run_sim(exes[0], "equilibrium", "--linsol", k)
        assert r.code == 0, r.stderr
        rows = [line.split(",") for line in r.stdout.splitlines()[2:]]
        rest[k] = {name: float(value) for name, _, value, *_ in rows}
    assert len(rest["klu"]) > 90
    for name, v in rest["dense"].items():
        assert rest["klu"][name] == pytest.approx(v, rel=1e-9, abs=1e-15), name
