#!/usr/bin/env python3
"""Reproduce Table 3 of shared/seeds/001_*.txt with models/stance/stance.nm:
the open-loop MRE, then the optimised MRE of delayed negative, delayed
either-sign and undelayed feedback, five starts each (the model's optimise
blocks; each runs its starts on every CPU). Writes every result's JSON to OUT_DIR and prints the
table side by side with the seed's. Takes about 10 minutes on two cores.

Usage: table3.py BUILD_DIR OUT_DIR
"""
import argparse
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
RUNS = [  # (file, label, seed's Table 3: MRE and ankle, knee, hip stiffness, simulator arguments)
    ("negative", "delayed negative feedback (CL_DNF)", "+0.78; 1152, 760, 565",
     ["optimise", "negative"]),
    ("any_sign", "delayed, either sign (CL_DAF)", "-0.41; 1164, 1139, 319", ["optimise", "any_sign"]),
    ("no_delay", "no delay, negative feedback (CL_NNF)", "-0.87; 1243, 814, 2170",
     ["optimise", "negative", "--set", "T=0"]),
    ("no_delay_any_sign", "no delay, either sign", "", ["optimise", "any_sign", "--set", "T=0"]),
]
SEGMENTS, TORQUES = "body.phi1,body.phi2,body.phi3", "body.tau_a,body.tau_k,body.tau_h"


def mre(exe: Path, *args: str) -> float:
    """The MRE line of `exe eig`."""
    out = subprocess.run([str(exe), "eig", *args], check=True, capture_output=True, text=True)
    return float(out.stdout.split("MRE ")[1].split()[0])


def joint_stiffness(exe: Path, *args: str) -> str:
    """Low-frequency stiffness of ankle, knee and hip (N*m/rad), the diagonal
    of -d(tau)/d(joint angles) from `stiffness` in the segment angles: the
    knee angle is phi2 - phi1, the hip phi3 - phi2."""
    out = subprocess.run([str(exe), "stiffness", "--position", SEGMENTS, "--torque", TORQUES, *args],
                         check=True, capture_output=True, text=True).stdout
    K = [[float(v) for v in line.split(",")[2:]] for line in out.splitlines() if ",linear," in line]
    return ", ".join(f"{-sum(K[j][j:]):.0f}" for j in range(3))


def optimise(exe: Path, out_dir: Path, name: str, args: list) -> dict:
    """Run one optimisation; its JSON goes to OUT_DIR/NAME.json."""
    out = subprocess.run([str(exe), *args], check=True, capture_output=True, text=True)
    (out_dir / f"{name}.json").write_text(out.stdout)
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("build", type=Path)
    ap.add_argument("out", type=Path)
    a = ap.parse_args()
    exe = a.build / "models" / "stance"
    a.out.mkdir(parents=True, exist_ok=True)
    results = {name: optimise(exe, a.out, name, args) for name, _, _, args in RUNS}
    torque = a.out / "stance_torque"  # the skeleton alone, under constant joint torques
    subprocess.run([sys.executable, "-m", "nmc", "build", str(REPO / "tests" / "e2e" / "models"
                    / "stance_torque.nm"), "-o", str(torque)], check=True, capture_output=True)
    rows = [("skeleton under torque control (OL_T)", "+17.49", f"{mre(torque):+.3f}", ""),
            ("open loop, nine muscles (OL_9)", "+2.51; 172, 252, 748",
             f"{mre(exe, '--delays', 'pade:5'):+.3f}; {joint_stiffness(exe)}", "")]
    for name, label, seed, args in RUNS:
        r = results[name]
        starts = ", ".join(f"{s['objective']:+.3f}" for s in r["starts"])
        k = joint_stiffness(exe, "--params", str(a.out / f"{name}.json"), *args[2:])
        rows.append((label, seed, f"{r['best']:+.3f}; {k}", starts))
    lines = ["| condition | seed, Table 3: MRE (1/s); ankle, knee, hip stiffness (N*m/rad) "
             "| stance.nm | the five starts (MRE) |",
             "|---|---|---|---|"] + [f"| {a} | {b} | **{c}** | {d} |" for a, b, c, d in rows]
    (a.out / "table3.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
