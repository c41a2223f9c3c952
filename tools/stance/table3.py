#!/usr/bin/env python3
"""Reproduce Table 3 of shared/seeds/001_*.txt with models/stance/stance.nm:
the torque-controlled skeleton, the open loop with three, six and nine
muscles (OL_9: the cocontraction that minimises the MRE, active states up
to 0.995, and under the seed's closed-loop bound 0.25), the seed's
maximum-attainable-stiffness grid, and the optimised MRE of delayed
negative, delayed either-sign and undelayed feedback, each jointly with the
cocontraction under the 0.25 bound (the model's optimise blocks, five
starts each, run on every CPU). Writes every result's JSON to OUT_DIR and
prints the table side by side with the seed's. Shows a progress bar per
optimisation and the grid search (tqdm: rate and time left) and a line per
finished step with the elapsed time; takes
about 13 minutes on two cores.

Usage: table3.py BUILD_DIR OUT_DIR
"""
import argparse
import itertools
import json
import re
import subprocess
import sys
import time
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[2]
FULL = ["--set", "q_max=0.995"]  # resting active states up to 0.995 (stimulations below 1)
RUNS = [  # (file, label, seed's Table 3: MRE and ankle, knee, hip stiffness, simulator arguments)
    ("open_loop", "open loop, nine muscles (OL_9)", "+2.51; 172, 252, 748", ["optimise", "open_loop", *FULL]),
    ("open_loop_bounded", "open loop, nine muscles, active states below 0.25", "",
     ["optimise", "open_loop"]),
    ("negative", "delayed negative feedback (CL_DNF)", "+0.78; 1152, 760, 565",
     ["optimise", "negative"]),
    ("any_sign", "delayed, either sign (CL_DAF)", "-0.41; 1164, 1139, 319", ["optimise", "any_sign"]),
    ("no_delay", "no delay, negative feedback (CL_NNF)", "-0.87; 1243, 814, 2170",
     ["optimise", "negative", "--set", "T=0"]),
    ("no_delay_any_sign", "no delay, either sign", "", ["optimise", "any_sign", "--set", "T=0"]),
]
SEGMENTS, TORQUES = "body.phi1,body.phi2,body.phi3", "body.tau_a,body.tau_k,body.tau_h"
# OL_3: the biarticular muscles and the flexors at their least force, so
# that the monoarticular extensors alone hold the posture
OFF = {"s_a": 0, "s_k": 0, "s_h": 0, "s_gas": 0, "s_rf": 0, "s_ham": 0}
# OL_6: each monoarticular pair at its most cocontraction (one of the pair
# at active state 0.995), the biarticular muscles at their least force
OL6 = {**OFF, "q_max": 0.995, "s_a": 1, "s_k": 1, "s_h": 1}
# the grid of the maximal attainable stiffness: each joint's pair and the
# biarticular muscles that cross it, active states up to 0.995
CROSSING = [("s_a", ["s_gas"]), ("s_k", ["s_gas", "s_rf", "s_ham"]), ("s_h", ["s_rf", "s_ham"])]
GRID = [i / 10 for i in range(11)]
T0 = time.monotonic()


def say(text: str) -> None:
    """A progress line on stderr, stamped with the time since the start."""
    print(f"\r\033[K[{time.monotonic() - T0:7.1f} s] {text}", file=sys.stderr, flush=True)


def sets(params: dict) -> list:
    """--set arguments for params."""
    return [a for k, v in params.items() for a in ("--set", f"{k}={v!r}")]


def mre(exe: Path, *args: str) -> float:
    """The MRE line of `exe eig --delays pade:5`."""
    out = subprocess.run([str(exe), "eig", "--delays", "pade:5", *args], check=True,
                         capture_output=True, text=True)
    return float(out.stdout.split("MRE ")[1].split()[0])


def joint_stiffness(exe: Path, *args: str) -> list:
    """Low-frequency stiffness of ankle, knee and hip (N*m/rad), the diagonal
    of -d(tau)/d(joint angles) from `stiffness` in the segment angles: the
    knee angle is phi2 - phi1, the hip phi3 - phi2. The nonlinear check
    beside the linear result moves each angle by 1e-5 rad (its default 1e-4
    rad leaves the undelayed optimum's gluteals, at their least force,
    without a rest to settle to)."""
    out = subprocess.run([str(exe), "stiffness", "--position", SEGMENTS, "--torque", TORQUES,
                          "--delta", "1e-5", *args],
                         check=True, capture_output=True, text=True).stdout
    K = [[float(v) for v in line.split(",")[2:]] for line in out.splitlines() if ",linear," in line]
    return [-sum(K[j][j:]) for j in range(3)]


def holds(exe: Path, params: dict) -> bool:
    """Whether the posture can be held at params: the pairs can balance what
    the biarticular muscles leave them (else the model's forces are NaN and
    `equilibrium` fails)."""
    return subprocess.run([str(exe), "equilibrium", *sets(params)], capture_output=True).returncode == 0


def row_at(exe: Path, params: dict) -> str:
    """MRE and joint stiffnesses at params, as the table prints them."""
    k = joint_stiffness(exe, *sets(params))
    return f"{mre(exe, *sets(params)):+.3f}; " + ", ".join(f"{v:.0f}" for v in k)


def max_stiffness(exe: Path) -> list:
    """The seed's grid search: for each joint, the most stiffness its pair's
    cocontraction and the biarticular muscles across it give while the
    posture is held (every active state at most 0.995), the other pairs at
    their least cocontraction; steps of 0.1 in each s. Returns (stiffness,
    params) per joint."""
    best = []
    for j, (pair, bis) in enumerate(CROSSING):
        top = (float("-inf"), {})
        for values in tqdm(list(itertools.product(GRID, repeat=1 + len(bis))), unit="point",
                           desc=f"grid, joint {j + 1}", file=sys.stderr, leave=False):
            params = {**OFF, "q_max": 0.995, **dict(zip([pair, *bis], values))}
            if not holds(exe, params):
                continue
            k = joint_stiffness(exe, *sets(params))[j]
            if k > top[0]:
                top = (k, params)
        best.append(top)
        say(f"max stiffness, joint {j + 1} of 3: {top[0]:.0f} N*m/rad at {top[1]}")
    return best


def optimise(exe: Path, out_dir: Path, name: str, args: list) -> tuple:
    """Run one optimisation, drawing its stderr progress as a tqdm bar of
    evaluations (rate, time left); its JSON goes to OUT_DIR/NAME.json.
    Returns (the result, its seconds)."""
    t0 = time.monotonic()
    with open(out_dir / f"{name}.log", "w") as log, \
            tqdm(total=None, unit="eval", desc=name, file=sys.stderr, leave=False) as bar:
        p = subprocess.Popen([str(exe), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for line in p.stderr:
            log.write(line)
            m = re.search(r"(\d+)/(\d+) starts done, (\d+) evaluations of a budget of (\d+), "
                          r"best ([-+0-9.e]+?),", line)
            if m:
                bar.total = int(m.group(4))
                bar.update(int(m.group(3)) - bar.n)
                bar.set_postfix_str(f"{m.group(1)}/{m.group(2)} starts, best {float(m.group(5)):+.3f}")
        stdout = p.stdout.read()
        if p.wait() != 0:
            sys.exit(f"{exe.name} {' '.join(args)} failed; see {out_dir / (name + '.log')}")
    (out_dir / f"{name}.json").write_text(stdout)
    return json.loads(stdout), time.monotonic() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("build", type=Path)
    ap.add_argument("out", type=Path)
    a = ap.parse_args()
    exe = a.build / "models" / "stance"
    a.out.mkdir(parents=True, exist_ok=True)
    torque = a.out / "stance_torque"  # the skeleton alone, under constant joint torques
    subprocess.run([sys.executable, "-m", "nmc", "build", str(REPO / "tests" / "e2e" / "models"
                    / "stance_torque.nm"), "-o", str(torque)], check=True, capture_output=True)
    ol_t = subprocess.run([str(torque), "eig"], check=True, capture_output=True, text=True).stdout
    rows = [("skeleton under torque control (OL_T)", "+17.49", f"{float(ol_t.split('MRE ')[1].split()[0]):+.3f}", ""),
            ("open loop, three muscles (OL_3)", "+7.41; 74, 35, 61", row_at(exe, OFF), "")]
    rows.append(("open loop, six muscles (OL_6)", "+2.85; 229, 128, 361", row_at(exe, OL6), ""))
    say("OL_3, OL_6 done")
    grid = max_stiffness(exe)
    (a.out / "max_stiffness.json").write_text(json.dumps([{"stiffness": k, "params": p} for k, p in grid],
                                                         indent=1) + "\n")
    for name, label, seed, args in RUNS:
        r, seconds = optimise(exe, a.out, name, args)
        starts = ", ".join(f"{s['objective']:+.3f}" for s in r["starts"])
        k = joint_stiffness(exe, "--params", str(a.out / f"{name}.json"), *args[2:])
        say(f"{label}: MRE {r['best']:+.3f} ({seconds:.0f} s)")
        rows.append((label, seed, f"{r['best']:+.3f}; " + ", ".join(f"{v:.0f}" for v in k), starts))
        if name == "open_loop":
            rows.append(("maximal attainable stiffness (grid)", "230, 318, 791",
                         ", ".join(f"{k:.0f}" for k, _ in grid), ""))
    lines = ["| row (label) | seed, Table 3: MRE (1/s); ankle, knee, hip stiffness (N*m/rad) "
             "| **stance.nm** | the five starts (MRE) |",
             "|---|---|---|---|"] + [f"| {a} | {b} | **{c}** | {d} |" for a, b, c, d in rows]
    (a.out / "table3.md").write_text("\n".join(lines) + "\n")
    say(f"done in {time.monotonic() - T0:.0f} s")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
