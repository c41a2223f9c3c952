"""What the compiler writes into C (issue 11): model text is data, never
code. Every string of a model reaches C through one escaping function
(emit_c.c_string) or not at all; names become identifiers that cannot
collide or clash with a header's macro; and the simulator reads units with
the compiler's own table, written into the model."""
import os
import re
import subprocess

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import REPO, nmc, run
from nmc.diagnostics import NmErrors
from nmc.emit_c import Emitter, c_string, emit_c
from nmc.pipeline import front_end

CC = os.environ.get("CC", "cc")
INCLUDE = REPO / "runtime" / "include"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror"]

# C code that, if it ever reaches the compiler as code, prints INJECTED when
# the simulator starts. It has no '"' and no '/' (a model string holds no
# '"'; a path splits at '/').
EVIL = ("extern int puts(const char *); __attribute__((constructor)) static void "
        "evil(void) { static const char w[] = {'I','N','J','E','C','T','E','D',0}; puts(w); }")
BREAKOUT = f"x */ {EVIL} /* y"


# ------------------------------------------------------------ c_string

TRIGRAPHS = ["??=", "??(", "??/", "??)", "??'", "??<", "??!", "??>", "??-"]
HOSTILE = [
    "", '"', "\\", "\\\\", '\\"', "*/", "/*", "*/ int x; /*", "//", "\\\n", "?", "??", "???/",
    "?\\?", *TRIGRAPHS, "".join(TRIGRAPHS), "??/n", "\n", "\r", "\r\n", "\t", "\0", "\0" + "7",
    "\x01\x02\x1b[31m", "\x1b" + "12", "\x7f", "".join(map(chr, range(32))), "µ", "μm",
    "😀", "\u2028\u2029", "\ufeff", "é\u0301", "\U0010ffff", "%s%n%d", "a" * 100_000,
    ("??/\"\\*/µ\0" * 500),
]


def c_round_trip(texts: list[str], tmp_path) -> list[bytes]:
    """Compile a C program holding c_string(t) for each text (-Wall -Wextra
    -Werror, trigraphs on as in -std=c99) and return the bytes it holds."""
    lines = ["#include <stdio.h>"]
    for i, t in enumerate(texts):
        lines.append(f"static const char s{i}[] = {c_string(t)};")
    lines.append("int main(void)\n{")
    for i in range(len(texts)):  # length first: the literal may hold NULs
        lines.append(f'    printf("%zu:", sizeof s{i} - 1);')
        lines.append(f"    fwrite(s{i}, 1, sizeof s{i} - 1, stdout);")
    lines.append("    return 0;\n}\n")
    src, exe = tmp_path / "lit.c", tmp_path / "lit"
    src.write_text("\n".join(lines), encoding="ascii")  # c_string writes ASCII only
    cc = subprocess.run([CC, *CFLAGS, "-Wtrigraphs", "-o", str(exe), str(src)],
                        capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-3000:]
    out = subprocess.run([str(exe)], capture_output=True, check=True).stdout
    got = []
    while out:
        n, _, out = out.partition(b":")
        got.append(out[:int(n)])
        out = out[int(n):]
    return got


def test_c_string_round_trips_hostile_strings(tmp_path):
    got = c_round_trip(HOSTILE, tmp_path)
    assert got == [t.encode("utf-8") for t in HOSTILE]


def test_c_string_writes_no_trigraph_comment_or_raw_control():
    for t in HOSTILE:
        lit = c_string(t)
        assert lit.isascii() and lit.isprintable() and "??" not in lit, lit[:80]


# Any text a model file can hold: UTF-8 (a lone surrogate cannot be decoded from one).
@settings(max_examples=8, deadline=None, database=None)
@given(st.lists(st.text(st.one_of(st.sampled_from('?"\\/*\n\r\0=(<'), st.characters(codec="utf-8")),
                        max_size=60), min_size=20, max_size=40))
def test_c_string_round_trips_any_text(tmp_path_factory, texts):
    got = c_round_trip(texts, tmp_path_factory.mktemp("lit"))
    assert got == [t.encode("utf-8") for t in texts]


# ------------------------------------------------------------ injection

MODEL_BODY = """
param k = 2 1/s "rate"
state x = 1
x' = -k * x

experiment free {
  duration 10 ms
  sample 1 ms
}
"""


def list_of(exe) -> str:
    """`exe --list` (asserting it worked and no injected code ran)."""
    p = run([exe, "--list"])
    assert p.code == 0, p.stderr
    assert "INJECTED" not in p.stdout + p.stderr
    return p.stdout


def test_title_cannot_close_a_comment(model, build):
    exe = build(model(f'model m "{BREAKOUT}"\n' + MODEL_BODY))
    assert list_of(exe).splitlines()[0] == f"model m: {BREAKOUT}"


@pytest.mark.parametrize("tri", TRIGRAPHS)
def test_trigraph_in_title_is_kept(model, build, tri):
    title = f"a{tri}b \\ c{tri}"
    exe = build(model(f'model m "{title}"\n' + MODEL_BODY))
    assert list_of(exe).splitlines()[0] == f"model m: {title}"


def test_doc_string_is_kept_byte_for_byte(model, build):
    doc = f"d??/ \\ ??' {BREAKOUT} µ ??-"
    exe = build(model('model m "t"\n' + MODEL_BODY.replace('"rate"', f'"{doc}"')))
    row = next(line for line in list_of(exe).splitlines() if line.startswith("  k "))
    assert row.endswith(" " + doc)


def test_table_column_name_cannot_close_a_comment(model, build, tmp_path):
    column = f"v {BREAKOUT}"
    (tmp_path / "f.csv").write_text(f't,"{column}"\n0,1\n1,3\n')
    exe = build(model(f'model m "t"\nlet y = table("f.csv", "{column}")\n' + MODEL_BODY))
    p = run([exe, "--record", "y"])
    assert p.code == 0, p.stderr
    assert "INJECTED" not in p.stdout
    assert p.stdout.splitlines()[3].split(",") == ["0", "1"]  # header, units, provenance, t = 0


def test_table_path_cannot_close_a_comment(model, build, tmp_path):
    rel = f"x*/ {EVIL} /*.csv"
    (tmp_path / rel).parent.mkdir(parents=True)
    (tmp_path / rel).write_text("t,v\n0,1\n1,3\n")
    exe = build(model(f'model m "t"\nlet y = table("{rel}", "v")\n' + MODEL_BODY))
    p = run([exe, "--record", "y"])
    assert p.code == 0, p.stderr
    assert "INJECTED" not in p.stdout
    assert p.stdout.splitlines()[3].split(",") == ["0", "1"]


def test_delay_text_cannot_close_a_comment(model, build):
    # The audit quotes a delay as written, comments included.
    exe = build(model('model m "t"\nparam k = 2 1/s\nstate x = 1\n'
                      f"x' = -k * delay(x, 1 ms # {BREAKOUT}\n  + 0 s)\n"))
    assert "delay(x, 1 ms" in list_of(exe)


def test_file_name_is_kept_byte_for_byte(model, build):
    name = 'n??-a"q\\??=.nm'
    exe = build(model('model m "t"\n' + MODEL_BODY, name=name))
    assert f"source {name}" in list_of(exe).splitlines()


# Every string a model may hold, each hostile and marked ZQX<i>: the C may
# hold them only inside string literals, escaped.
def hostile(i: int) -> str:
    return f"ZQX{i} */ ??/ \\ ??= /* µ😀 '"


def everything_hostile(tmp_path) -> str:
    (tmp_path / "d.csv").write_text(f't,"{hostile(2)}",x\n0,1,2\n1,3,4\n', encoding="utf-8")
    sub = tmp_path / hostile(3).replace("/", "|")
    sub.mkdir()
    (sub / "e.csv").write_text("t,v\n0,1\n1,2\n")
    return f'''model m "{hostile(0)}"
param k = 2 1/s "{hostile(1)}"
param tau = 1 ms
input push : N = 0 N "{hostile(4)}"
state x = 1 "{hostile(5)}"
let a = table("d.csv", "{hostile(2)}")
let b = table("{sub.name}/e.csv", "v")
x' = -k * (x + a + b + push / 1 N + delay(x, tau # {hostile(6)}
    + 0 s))
experiment free {{
  duration 1 s
  sample 10 ms
}}
optimise fitting {{
  vary k in [0, 10]
  minimise fit x to "d.csv" over free
}}
'''


def outside_literals(c: str) -> str:
    """The C text with every string and character literal removed."""
    return re.sub(r'"(?:[^"\\\n]|\\.)*"|\'(?:[^\'\\\n]|\\.)*\'', "", c)


def test_no_model_text_outside_string_literals(tmp_path):
    text = everything_hostile(tmp_path)
    c = emit_c(front_end(text, str(tmp_path / "m.nm")))
    rest = outside_literals(c)
    assert "ZQX" not in rest, rest[rest.index("ZQX") - 200:][:400]
    for i in (0, 1):  # the title and a param's doc; the others have no place in C
        assert c_string(hostile(i)) in c
    proc = subprocess.run([CC, *CFLAGS, "-Wtrigraphs", "-c", "-x", "c", "-", "-o", os.devnull,
                           "-I", str(INCLUDE)], input=c, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


# ------------------------------------------------------------ identifiers

NASTY_NAMES = ["int", "double", "return", "main", "p", "x", "u", "v", "b", "ev", "given",
               "NM_MODEL", "nm_main", "table0", "exp0_set", "fabs", "isnan", "NULL", "HUGE_VAL",
               "P_k", "S_x", "_", "__x", "k_2"]


def test_names_never_collide_or_clash(model, build):
    params = "\n".join(f"param {n} = {i + 1}" for i, n in enumerate(NASTY_NAMES))
    lets = "\n".join(f"let l_{n} = {n}" for n in NASTY_NAMES)
    # c.k (an instance's param) and c_k mangle alike; both are params.
    text = (f'model m "t"\ncomponent comp(k = 7) {{\n  output y = k\n}}\nc = comp()\n'
            f"param c_k = 8\nparam c_k_2 = 9\nlet l_ck = c_k\nlet l_ck2 = c_k_2\n"
            f"{params}\n{lets}\nstate z = 1\nz' = -z / 1 s\n")
    path = model(text)
    e = Emitter(front_end(path.read_text(), str(path)))
    names = list(e.c_names.values())
    assert len(set(names)) == len(names)
    exe = build(path)
    p = run([exe, "--set", "c.k=70", "--set", "c_k=80", "--t-end", "1 ms", "--sample", "1 ms",
             "--record", "c.y,l_ck,l_ck2,l_int,l_p,l_k_2"])
    assert p.code == 0, p.stderr
    want = [1 + NASTY_NAMES.index(n) for n in ("int", "p", "k_2")]
    assert p.stdout.splitlines()[3].split(",") == ["0", "70", "80", "9"] + [str(w) for w in want]


def header_macros(std: str) -> set[str]:
    """Macros of the headers generated code includes, under one -std."""
    p = subprocess.run([CC, f"-std={std}", "-E", "-dM", "-x", "c", "-", "-I", str(INCLUDE)],
                       input="#include <math.h>\n#include <nm/nm.h>\n", capture_output=True,
                       text=True, check=True)
    return {line.split()[1].split("(")[0] for line in p.stdout.splitlines()}


@pytest.mark.parametrize("std", ["c99", "gnu99", "gnu11"])
def test_names_never_redefine_a_header_macro(std):
    kinds = {"P": "param {} = 1", "S": "state {} = 1\n{}' = 0", "U": "input {} = 0",
             "V": "let {} = 1"}
    macros = sorted(m for m in header_macros(std) if re.fullmatch(r"[PSUV]_[A-Za-z_]\w*", m))
    decls = [kinds[m[0]].format(m[2:], m[2:]) for m in macros]
    c = emit_c(front_end('model m "t"\n' + "\n".join(decls) + "\n", "m.nm"))
    proc = subprocess.run([CC, f"-std={std}", "-Wall", "-Wextra", "-Werror", "-c", "-x", "c", "-",
                           "-o", os.devnull, "-I", str(INCLUDE)],
                          input=c, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]


# ------------------------------------------------------------ units

# (unit as written in a model and in --set, its SI scale or None if refused)
UNITS = [
    ("ms", 1e-3), ("kHz", 1e3), ("mm/s", 1e-3), ("N*m/rad", 1.0), ("pps/nA", 1e9),
    ("1/ms", 1e3), ("m^2", 1.0), ("kg*m^2/s^2", 1.0), ("mrad", 1e-3), ("deg", 0.017453292519943295),
    ("µm", 1e-6), ("μm", 1e-6), ("um", 1e-6), ("mg", 1e-6), ("kg", 1.0), ("cd", 1.0),
    ("min", 60.0), ("h", 3600.0), ("MPa", 1e6), ("kJ", 1e3), ("mV", 1e-3), ("GW", 1e9),
    ("cm^3", 1e-6), ("m^100", 1.0),
    ("kpps", None), ("Gpps", None), ("kkg", None), ("mkg", None), ("mdeg", None), ("kmin", None),
    ("kh", None), ("xyz", None), ("m^101", None), ("pm^30", None), ("h^100", None),
]
DIMS = {}  # the params of the unit test's model, one per dimension (filled below)


def compiler_scale(unit: str):
    """(SI scale, dimension) of `param k = 1 UNIT` by the compiler, None if refused."""
    try:
        ir = front_end(f'model u "t"\nparam k = 1 {unit}\n', "u.nm")
    except NmErrors as e:
        assert all("unit" in str(x) for x in e.errors), e.errors
        return None
    q = ir.params[0]
    return q.value.value, q.dim


@pytest.fixture(scope="module")
def unit_sim(tmp_path_factory):
    """A simulator with one param per dimension of the accepted units."""
    for unit, scale in UNITS:
        if scale is not None:
            DIMS.setdefault(compiler_scale(unit)[1], (f"p{len(DIMS)}", unit))
    text = 'model u "t"\n' + "".join(f"param {n} = 1 {u}\n" for n, u in DIMS.values())
    path = tmp_path_factory.mktemp("units") / "u.nm"
    path.write_text(text)
    exe = path.with_suffix("")
    p = nmc("build", path, "-o", exe)
    assert p.code == 0, p.stderr
    return exe


def param_value(exe, name: str, setting: str):
    """The value --list shows for name after --set, or the error line."""
    p = run([exe, "--set", setting, "--list"])
    if p.code != 0:
        return p.stderr.strip()
    line = next(line for line in p.stdout.splitlines() if line.startswith(f"  {name} "))
    # name, value, unit (declared), bounds, SI value and unit ("-": as declared), where
    cells = re.split(r"\s{2,}", line.strip())
    return float((cells[1] if cells[4] == "-" else cells[4]).split()[0])


@pytest.mark.parametrize("unit, scale", UNITS)
def test_compiler_and_simulator_read_units_alike(unit_sim, unit, scale):
    got = compiler_scale(unit)
    if scale is None:
        assert got is None
        for name, _ in DIMS.values():  # refused whatever the param's dimension
            msg = param_value(unit_sim, name, f"{name}=1.5 {unit}")
            assert isinstance(msg, str) and "unit" in msg and "needs" not in msg, msg
        return
    assert got is not None and got[0] == pytest.approx(scale, rel=1e-15)
    name = DIMS[got[1]][0]
    assert param_value(unit_sim, name, f"{name}=1.5 {unit}") == pytest.approx(1.5 * scale,
                                                                             rel=1e-5)


# (param's unit, a value of another dimension)
MISMATCHES = [("1/s", "3 m"), ("N/m", "2 N"), ("kg", "2 s"), ("m^2", "1 N*s/m"),
              ("mol", "1 cd"), ("N*m/rad", "4 W"), ("V", "1 A*s"), ("Pa", "1 m/s^2"),
              ("", "2 m/s"), ("s", "5 rad")]


def dimension_words(message: str) -> list[str]:
    return [a or b for a, b in re.findall(r"\(([a-z][a-z ]*)\)|\b(dimensionless)\b", message)]


MISMATCH_MODEL = 'model u "t"\n' + "".join(f"param k{i} = 1 {u}\n" for i, (u, _) in
                                           enumerate(MISMATCHES))


@pytest.fixture(scope="module")
def mismatch_sim(tmp_path_factory):
    path = tmp_path_factory.mktemp("dims") / "u.nm"
    path.write_text(MISMATCH_MODEL)
    p = nmc("build", path, "-o", path.with_suffix(""))
    assert p.code == 0, p.stderr
    return path.with_suffix("")


@pytest.mark.parametrize("i", range(len(MISMATCHES)))
def test_same_dimension_words_in_both_messages(mismatch_sim, i):
    value = MISMATCHES[i][1]
    with pytest.raises(NmErrors) as e:
        front_end(MISMATCH_MODEL + f"experiment e {{\n  set k{i} = {value}\n}}\n", "u.nm")
    compiler = str(e.value.errors[0])
    p = run([mismatch_sim, "--set", f"k{i}={value}"])
    p.assert_clean_error()
    simulator = p.stderr.strip()
    # compiler: "expected NEED, got HAVE"; simulator: "HAVE, k needs NEED"
    assert dimension_words(compiler)[::-1] == dimension_words(simulator), (compiler, simulator)
    assert dimension_words(compiler), compiler

