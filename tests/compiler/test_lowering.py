"""Lowering: SI values, declared units for bare numbers, dependency order,
and the generated C compared with a checked-in golden file."""
import os
import re
import textwrap
from pathlib import Path

import pytest

from nmc.dependencies import let_reads
from nmc.emit_c import emit_c
from nmc.pipeline import front_end

from conftest import compile_c

REPO = Path(__file__).resolve().parents[2]
GOLDEN = Path(__file__).parent / "golden"


def lower(src):
    return front_end(textwrap.dedent(src).lstrip(), "m.nm")


def test_bare_numbers_take_the_declared_unit():
    ir = lower("""
    model m
    param a = 5 : mm
    param Kp = 1200 N*m/rad in [0, 3000]
    param tau = 35 ms in [0, 100]
    state x : mm = 2
    x' = 0 m/s
    experiment e { set tau = 40 }
    """)
    p = {q.name: q for q in ir.params}
    assert p["a"].value.value == pytest.approx(0.005)
    assert (p["Kp"].lo, p["Kp"].hi) == (0.0, 3000.0)
    assert p["tau"].hi == pytest.approx(0.1)
    assert ir.states[0].value.value == pytest.approx(0.002)
    assert ir.experiments[0].sets == [("tau", None, pytest.approx(0.04))]


def test_params_and_lets_in_dependency_order():
    ir = lower("""
    model m
    param b = 2 * a
    param a = 3
    let y = z + 1
    let z = a
    """)
    assert [q.name for q in ir.params] == ["a", "b"]
    assert [q.name for q in ir.lets] == ["z", "y"]


def test_consts_are_folded():
    ir = lower("""
    model m
    const g = 9.81 m/s^2
    const h = 2 * g
    let w = h
    """)
    assert ir.lets[0].value.value == pytest.approx(19.62)


def test_variant_merges_its_base():
    ir = lower("""
    model m
    param k = 1 in [0, 10]
    experiment e {
      duration 2 s
      set k = 2
    }
    variant v of e { set k = 3 }
    """)
    e, v = ir.experiments
    assert (v.duration, v.sample, v.sets, v.base) == (2.0, 0.002, [("k", None, 3.0)], "e")


def test_generated_c_matches_golden():
    src = REPO / "models" / "examples" / "oscillator.nm"
    c = emit_c(front_end(src.read_text(), "oscillator.nm"))
    golden = GOLDEN / "oscillator.c"
    if os.environ.get("NM_UPDATE_GOLDEN"):
        golden.parent.mkdir(exist_ok=True)
        golden.write_text(c)
    assert c == golden.read_text(), "generated C changed; rerun with NM_UPDATE_GOLDEN=1 if intended"


def test_signals_some_computes_a_let_only_where_it_is_needed():
    """let_reads names the lets each let reads (element by element, one
    element, reduced; a delayed value is none); signals_some computes and
    copies each let, its delayed look-up too, under its own need[k], states
    always; and the C compiles warning-free at -O2 (where gcc looks for
    values that may be used unset)."""
    ir = lower("""
    model m
    param T = 10 ms
    component unit() {
      state x = 1
      let r = 2 * x
      let s = r + 1
      x' = -s / 1 s
    }
    pool = unit[3]()
    state z = 0
    let late = delay(z, T)
    let total = sum(pool.r) + late
    let one = pool[1].s
    let free = exp(-z)
    z' = (1 - z) / 1 s
    """)
    names = [q.name for q in ir.lets]
    assert {names[k]: {names[j] for j in r} for k, r in enumerate(let_reads(ir))} == {
        "pool.r": set(), "pool.s": {"pool.r"}, "late": set(), "total": {"pool.r", "late"},
        "one": {"pool.s"}, "free": set()}
    c = emit_c(ir)
    some = c[c.index("static void signals_some("):c.index("static const int let_reads_at[]")]
    late, pool_s = names.index("late"), names.index("pool.s")
    assert (f"    if (need[{late}]) {{\n        V_late = nm_delayed(ev, 0, t, x);\n"
            f"        y[10] = V_late;\n    }}\n") in some
    assert (f"    if (need[{pool_s}]) {{\n        for (int i = 0; i < 3; i++) {{\n"
            "            V_pool_s(i) = (V_pool_r(i) + 1.0);\n"
            "            y[5 + (i) * 2] = V_pool_s(i);\n        }\n    }\n") in some
    assert some.count("if (need[") == len(names)
    assert "    y[3] = S_z;\n" in some
    assert "static const int signal_let[] = { -1, -1, 0, 1, 2, 3, 4, 5 };\n" in c  # by row
    compile_c(c, "-O2")


def test_delay_descriptors_name_own_states_twins_and_inputs():
    """Each delay's descriptor (nm_delay_info): the states its quantity
    reads itself (own) beside those read through its inner delays too
    (states); 1 + the first delay of the same quantity and history
    (alias: b2 of b, by another param, whose value is compared at run
    time; c, another quantity, none); and the inputs its source computes
    (delayN_inputs, one flag per input row; a delay that reads none calls
    no inputs_at); and whose corners it carries (delayN_breaks: its inputs'
    rows, then the equations' own stimuli; NULL where it reads neither)."""
    ir = lower("""
    model m
    input u = 0
    input w = 0
    param T = 10 ms
    param T2 = 10 ms
    state x = 1
    state y = 0
    let r = x + u
    let a = delay(y, T)
    let q = r + a
    let b = delay(q, T)
    let b2 = delay(q, T2)
    let c = delay(x, T)
    x' = (b + b2 + c + w - x) / 1 s
    y' = (x - y) / 1 s
    """)
    by_text = {d.text: d for d in ir.delays}
    da, db, db2, dc = (by_text[t] for t in ("delay(y, T)", "delay(q, T)", "delay(q, T2)", "delay(x, T)"))
    assert [k for k, _ in db.own] == [0] and sorted(k for k, _ in db.states) == [0, 1]
    assert [k for k, _ in da.own] == [1]
    c = emit_c(ir)
    rows = c[c.index("static const nm_delay_info delays[] = {"):]
    row = {d.text: next(line for line in rows.splitlines() if f'"{d.text}"' in line) for d in ir.delays}
    assert row["delay(q, T2)"].endswith(f", {db.index + 1}, delay{db2.index}_breaks }},")
    assert row["delay(q, T)"].endswith(f", 0, delay{db.index}_breaks }},")
    for d in (da, dc):
        assert row[d.text].endswith(", 0, NULL },")
    assert f"static const unsigned char delay{db.index}_inputs[] = {{ 1, 0 }};" in c
    assert f"static const unsigned char delay{db.index}_breaks[] = {{ 1, 0, 0 }};" in c
    assert f"delay{da.index}_inputs" not in c and f"delay{dc.index}_inputs" not in c
    compile_c(c, "-O2")


def test_a_delay_of_a_stimulus_carries_the_equations_own_corners():
    """A delayed quantity that names a stimulus itself (not through an
    input) carries the corners next_break gives for need[n_input], and
    next_break computes those only when asked for them."""
    ir = lower("""
    model m
    input u = 0
    state x = 0
    let s = x + step(1 s, 1)
    x' = (u + delay(s, 10 ms) - x) / 1 s
    """)
    (d,) = ir.delays
    c = emit_c(ir)
    assert f"static const unsigned char delay{d.index}_breaks[] = {{ 0, 1 }};" in c
    assert "    if (need == NULL || need[1]) {\n        b = nm_break_step(" in c
    compile_c(c, "-O2")


def test_whole_powers_are_products_and_other_powers_pow():
    """x^k and pow(x, k) for a whole number k, |k| <= 8, written in the model
    (a literal, a const, arithmetic of numbers) are nm_powi(x, k), in the
    values and in the derived Jacobian's k x^(k-1); other exponents pow."""
    c = emit_c(lower("""
    model m
    const n = 3
    param q = 2.5
    state x = 1
    let a = x^3
    let b = x^-2
    let c = pow(x, 4)
    let d = x^2.5
    let e = x^q
    let f = x^n + x^(2 * 2) + x^9
    x' = (a + b + c + d + e + f) * 1 1/s
    """))
    for line in ["V_a = nm_powi(S_x, 3);", "V_b = nm_powi(S_x, -2);", "V_c = nm_powi(S_x, 4);",
                 "V_d = pow(S_x, 2.5);", "V_e = pow(S_x, P_q);",
                 "V_f = ((nm_powi(S_x, 3) + nm_powi(S_x, 4)) + pow(S_x, 9.0));",
                 # the Jacobian (x^-2's 0 at x = 0 as a const exponent's -2.0 had it)
                 "const double nm_w2 = 3.0 * nm_powi(S_x, 2);",
                 "const double nm_w4 = ((S_x != 0.0) ? (-2.0) * nm_powi(S_x, -3) : 0.0);",
                 "const double nm_w6 = 4.0 * nm_powi(S_x, 3);",
                 "const double nm_w8 = 2.5 * pow(S_x, 1.5);",
                 "const double nm_w10 = P_q * pow(S_x, P_q - 1.0);",
                 "const double nm_w12 = 9.0 * nm_powi(S_x, 8);"]:
        assert "    " + line + "\n" in c, line
    assert set(re.findall(r"\b(?:nm_powi|pow)\([^()]*\)", c)) == {
        "nm_powi(S_x, 3)", "nm_powi(S_x, -2)", "nm_powi(S_x, 4)", "pow(S_x, 2.5)", "pow(S_x, P_q)",
        "pow(S_x, 9.0)", "nm_powi(S_x, 2)", "nm_powi(S_x, -3)", "pow(S_x, 1.5)",
        "pow(S_x, P_q - 1.0)", "nm_powi(S_x, 8)"}
    # warning-free, as models are built (the -2's temporary is gone, not unused)
    compile_c(c, "-O2")


def test_a_newline_inside_parentheses_continues_the_statement():
    ir = lower("""
    model m
    component c(k = 2 1/s,
                x0 = 3) {
      state x = x0
      x' = -k * max(x,
                    0)
    }
    a = c(k = 5 1/s)
    """)
    (state,) = ir.states
    assert state.name == "a.x"
    assert {p.name: p.value.value for p in ir.params} == {"a.k": 5.0, "a.x0": 3.0}


# ---- deep trees (issue 11): nothing recurses as deep as an expression is long

def _neg_chain(n):
    from nmc import ast
    from nmc.diagnostics import SourcePos
    from nmc.units import DIMENSIONLESS
    pos = SourcePos("m.nm", 1, 1, 1, 2)
    e = ast.Num(pos, 1.0, DIMENSIONLESS, "1")
    for _ in range(n):
        e = ast.Neg(pos, e)
    return e


def test_walk_map_and_evaluate_a_tree_100000_deep():
    from nmc import ast
    from nmc.ast import map_expr, walk
    from nmc.evaluate import evaluate
    e = _neg_chain(100_001)
    assert sum(1 for _ in walk(e)) == 100_002
    doubled = map_expr(e, lambda n: ast.Num(n.pos, 2.0, n.dim, "2") if isinstance(n, ast.Num) else n)
    assert evaluate(doubled, {}) == -2.0


def test_descend_passes_an_error_to_the_parent_step():
    """An exception in a child's step is raised at the parent's yield."""
    from nmc import ast
    seen = []

    def step(n):
        if isinstance(n, ast.Num):
            raise ValueError("leaf")
        try:
            return (yield n.operand) + 1
        except ValueError:
            seen.append(n)
            return 0
    assert ast.descend(step, _neg_chain(3)) == 2  # the innermost Neg catches, the others add 1
    assert len(seen) == 1


def test_find_cycles_through_5000_lets():
    from nmc.graph import find_cycles
    names = [f"a{i}" for i in range(5000)]
    graph = {n: [names[(i + 1) % 5000]] for i, n in enumerate(names)}
    assert find_cycles(graph) == [names]


def test_a_tf_expanded_from_a_long_sum():
    ir = lower("""
    model m
    input u = 1
    let y = tf(1 / (1 + """ + " + ".join(["s/1000"] * 2000) + """), u)
    """)
    (state,) = ir.states  # 1 + 2000 s/1000: first order, 2 s time constant
    assert state.name == "tf1.x1"


def test_a_fn_body_is_inlined_once_per_call_with_its_arguments():
    ir = lower("""
    model m
    const c = 10
    fn g(x, c) = x * c
    fn f(c) = g(c, 2) + c
    let y = f(3)
    """)
    (y,) = ir.lets
    from nmc.evaluate import evaluate
    assert evaluate(y.value, {}) == 9.0  # g(3, 2) + 3: the const c is shadowed by each fn's c
