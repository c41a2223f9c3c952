"""The model's own LCM type (issue 17): signal names mapped to LCM
identifiers (collisions, reserved words, a leading underscore, a name too
long for lcm-gen), the lcm-gen input nmc writes, exactly, and its
fingerprint, which the runtime puts on every named frame, equal to the one
lcm-gen computes (its Python and its C) for every model of the repository."""
import importlib.util
import re
import subprocess
from pathlib import Path

import pytest

from nmc import __version__
from nmc.diagnostics import NmErrors
from nmc.lcmtype import comment, identifiers, lcm_type
from nmc.pipeline import front_end

REPO = Path(__file__).resolve().parents[2]
NAMES = REPO / "tests" / "e2e" / "models" / "lcm_names.nm"


def test_identifiers_of_names_that_are_not_identifiers():
    names = ["a.b", "a_b", "pool[3].x", "pool_3_x", "utime", "t", "class", "class_", "_x",
             "encode", "frame_t", "double", "x" * 70, "x" * 70 + "y", "Ia.rate"]
    assert identifiers(names) == [
        "a_b_2", "a_b",                 # a name that is an identifier keeps it
        "pool_3_x_2", "pool_3_x",
        "utime_", "t_",                 # the frame's own fields
        "class__2", "class_",           # reserved, then taken
        "f_x", "encode_", "frame_t_", "double_",
        "x" * 55 + "_c71bd109", "x" * 55 + "_f560a7f0",  # 64 characters, distinct
        "Ia_rate"]


def test_comments_keep_one_line_of_plain_ascii():
    assert comment('µ */ /* "x" \\ \n\'`') == "? *? /? ?x? ? ???"


def test_the_lcm_file_of_hostile_names():
    text = lcm_type(front_end(NAMES.read_text(), str(NAMES))).source()
    assert text == f"""\
// The signals of model lcm_names by name: one frame per sample on
// <frame channel>.named (default nm.lcm_names.named), next to the
// generic nm.frame_t. Values in SI units; NaN: a signal the run does not
// record. Written by nmc {__version__}; decoders: lcm-gen -p|-c|-j|... this file.
package nm_lcm_names;

struct frame_t
{{
    int64_t utime;                                                             // us: wall clock live, simulation time in an --lcm-log
    double  t;                                                                 // s: simulation time
    double  p_1_x;                                                             // p[1].x: 1, state
    double  f_x;                                                               // _x: 1, state
    double  a_b_2;                                                             // a.b: 1, output
    double  q_y[2];                                                            // q[0..1].y: 1, output
    double  a_b;                                                               // a_b: 1, let
    double  utime_;                                                            // utime: 1, let
    double  class_;                                                            // class: 1, let
    double  encode_;                                                           // encode: 1, let
    double  frame_t_;                                                          // frame_t: 1, let
    double  a_very_long_name_of_a_signal_that_goes_on_and_on_beyond_7fa78bac;  // a_very_long_name_of_a_signal_that_goes_on_and_on_beyond_what_lcm_gen_takes: 1, let
    double  total;                                                             // total: 1, output
}}
"""


def _models():
    """(path, IR) of every model in models/ and tests/e2e/models that compiles alone."""
    out = []
    for path in sorted([*REPO.glob("models/*/*.nm"), *REPO.glob("tests/e2e/models/*.nm")]):
        try:
            out.append((path, front_end(path.read_text(), str(path))))
        except NmErrors:  # a fragment that other tests complete
            continue
    return out


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_fingerprint_is_lcm_gens_for_every_model(tmp_path):
    models = _models()
    assert len(models) >= 40 and any(p == NAMES for p, _ in models)
    for k, (path, ir) in enumerate(models):
        t = lcm_type(ir)
        d = tmp_path / str(k)
        d.mkdir()
        (d / "m.lcm").write_text(t.source())
        subprocess.run(["lcm-gen", "-p", "--ppath", str(d), "-c", "--c-cpath", str(d),
                        "--c-hpath", str(d), str(d / "m.lcm")], check=True, capture_output=True)
        py = _load(d / t.package / "frame_t.py").frame_t
        assert py._get_hash_recursive([]) == t.fingerprint, path
        assert [n for n in py.__slots__] == ["utime", "t"] + [f.ident for f in t.fields], path
        # lcm-gen's C: the struct's hash, rotated left by one as its
        # __..._hash_recursive does for a struct of primitives
        base = int(re.search(r"\(uint64_t\)0x([0-9a-f]{16})LL",
                             (d / f"{t.package}_frame_t.c").read_text()).group(1), 16)
        assert ((base << 1) & (2 ** 64 - 1)) | (base >> 63) == t.fingerprint, path


@pytest.mark.parametrize("model,fields,values", [
    ("models/pool/fuglevand1993.nm", 6, 244),  # arrays of 120: one field each
    ("models/examples/decay.nm", 1, 1),        # no outputs: the states
])
def test_the_fields_are_what_runs_record_by_default(model, fields, values):
    t = lcm_type(front_end((REPO / model).read_text(), str(REPO / model)))
    assert (len(t.fields), sum(f.count or 1 for f in t.fields)) == (fields, values)
