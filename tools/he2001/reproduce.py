#!/usr/bin/env python3
"""Reproduce He et al. 2001 (shared/seeds/000_*.txt) with the nm models in
models/he2001/: run every experiment and variant, write their CSVs, draw
Figs. 3, 4 and 6 (and Fig. 5's input) as the paper lays them out, with the
conditions overlaid, and print the static and dynamic stiffness table.

Usage: reproduce.py BUILD_DIR OUT_DIR
"""
import argparse
import csv
import subprocess
import sys
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RAMP_START, RAMP_END, RAMP_SIZE = 0.9, 1.4, 0.010  # s, s, m (Fig. 3)

SINGLE = [  # (run name, flag, name, label)
    ("ramp_normal", "--variant", "normal", "Normal: both loops intact"),
    ("ramp_no_RI", "--variant", "no_RI", "RI loop removed"),
    ("ramp_no_beta", "--variant", "no_beta", "β loop removed"),
    ("load_normal", "--experiment", "inertial_load", "Normal: both loops intact"),
    ("load_no_RI", "--variant", "load_no_RI", "RI loop removed"),
    ("load_no_beta", "--variant", "load_no_beta", "β loop removed"),
    ("load_and_drive", "--experiment", "load_and_drive", "Normal: load, then a step of drive"),
]
PAIR = [
    ("pair_coact", "--experiment", "drive_step", "Normal, IaIN coactivated"),
    ("pair_no_coact", "--variant", "no_coact", "Normal, no IaIN coactivation"),
    ("pair_no_RI", "--variant", "coact_no_RI", "RI loop removed (coactivated)"),
    ("pair_no_beta", "--variant", "coact_no_beta", "β loop removed (coactivated)"),
    ("pair_perturbation", "--experiment", "perturbation", "stochastic position perturbation"),
]


def read(path):
    """name -> column (SI) of an nm CSV."""
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f)]
    names = rows[0]
    data = np.array([[float(x) for x in r] for r in rows[1:] if r and not r[0].startswith("#")])
    return {n: data[:, i] for i, n in enumerate(names)}


def run(exe, flag, name, out):
    """Run one experiment or variant of a simulator into a CSV."""
    proc = subprocess.run([str(exe), flag, name, "--out", str(out)], capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"reproduce: {exe.name} {flag} {name} failed: {proc.stderr.strip()}")
    return read(out)


def stiffness(d):
    """(static, dynamic) stiffness in N/mm of a ramp-and-hold run.
    Static: force 1 s after the ramp's end minus force at its start, over
    10 mm. Dynamic: dF/dt over dl/dt, averaged over the ramp's middle 60 %
    (away from the corners, where the reflex transients are)."""
    t, f, length = d["t"], d["force"], d["length"]
    f0 = np.interp(RAMP_START, t, f)
    f1 = np.interp(RAMP_END + 1.0, t, f)
    static = (f1 - f0) / (RAMP_SIZE * 1e3)
    a, b = RAMP_START + 0.2 * (RAMP_END - RAMP_START), RAMP_END - 0.2 * (RAMP_END - RAMP_START)
    sel = (t >= a) & (t <= b)
    dfdt = np.gradient(f, t)[sel]
    dldt = np.gradient(length, t)[sel]
    dynamic = np.mean(dfdt / dldt) / 1e3
    return static, dynamic


def bode(exe, variant, out):
    """Frequency response stretch -> force of the clamped single muscle at
    rest, in one of the ramp-and-hold variants."""
    args = [str(exe), "bode", "stretch", "force", "--variant", variant, "--f", "0.5:100:120"]
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"reproduce: bode failed: {proc.stderr.strip()}")
    Path(out).write_text(proc.stdout)
    rows = [r.split(",") for r in proc.stdout.splitlines() if r and not r.startswith(("#", "f_hz"))]
    return np.array(rows, dtype=float)


def figure(runs, panels, title, path, t_range=None):
    """One column of panels, each a signal with the conditions overlaid."""
    fig, axes = plt.subplots(len(panels), 1, sharex=True, figsize=(7.5, 2.1 * len(panels)))
    styles = ["-", "--", ":", "-."]
    for ax, (letter, signal, scale, ylabel) in zip(axes, panels):
        for (label, d), style in zip(runs, styles):
            ax.plot(d["t"], d[signal] * scale, style, lw=1.4, label=label)
        ax.set_ylabel(ylabel)
        ax.text(0.01, 0.85, f"({letter})", transform=ax.transAxes)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("Time [s]")
    if t_range:
        axes[-1].set_xlim(*t_range)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("build", type=Path)
    p.add_argument("out", type=Path)
    a = p.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    single, pair = a.build / "models" / "he2001_single", a.build / "models" / "he2001_pair"
    data = {}
    for key, flag, name, label in SINGLE:
        data[key] = (label, run(single, flag, name, a.out / f"{key}.csv"))
    for key, flag, name, label in PAIR:
        data[key] = (label, run(pair, flag, name, a.out / f"{key}.csv"))

    ramp = [data[k] for k in ("ramp_normal", "ramp_no_RI", "ramp_no_beta")]
    figure(ramp, [("a", "rate", 1, "Motoneuron firing (p/s)"),
                  ("b", "spindle_rate", 1, "Spindle firing (p/s)"),
                  ("c", "length", 1e3, "Ramp (mm)"),
                  ("d", "force", 1, "Force (N)")],
           "Fig. 3: single muscle, 10 mm ramp-and-hold stretch at 20 mm/s", a.out / "fig3.png",
           (0.6, 2.5))
    load = [data[k] for k in ("load_normal", "load_no_RI", "load_no_beta")]
    figure(load, [("a", "rate", 1, "Motoneuron firing (p/s)"),
                  ("b", "spindle_rate", 1, "Spindle firing (p/s)"),
                  ("c", "length", 1e3, "Load movement (mm)"),
                  ("d", "force", 1, "Tendon force (N)")],
           "Fig. 4: single muscle, change of inertial load at t = 0.4 s", a.out / "fig4.png")
    figure([data["load_and_drive"]],
           [("a", "rate", 1, "Motoneuron firing (p/s)"), ("b", "length", 1e3, "Load movement (mm)"),
            ("c", "force", 1, "Tendon force (N)")],
           "Inertial load at 0.4 s, then a step of drive (1.75 nA) at 1.2 s", a.out / "fig4_drive.png")
    pairs = [data[k] for k in ("pair_coact", "pair_no_coact", "pair_no_RI", "pair_no_beta")]
    figure(pairs, [("a", "ag_rate", 1, "Agonist (p/s)"), ("b", "ant_rate", 1, "Antagonist (p/s)"),
                   ("c", "load", 1e3, "Load movement (mm)")],
           "Fig. 6: agonist-antagonist pair, step of drive to the agonist at 0.2 s",
           a.out / "fig6.png")
    pert = data["pair_perturbation"][1]
    vel = np.gradient(pert["load"], pert["t"])
    figure([("perturbation", {"t": pert["t"], "load": pert["load"], "vel": vel})],
           [("a", "load", 1e3, "Position (mm)"), ("b", "vel", 1e3, "Velocity (mm/s)")],
           f"Fig. 5's input: position sd {np.std(pert['load']) * 1e3:.2f} mm, "
           f"velocity sd {np.std(vel) * 1e3:.1f} mm/s", a.out / "fig5_input.png")

    ramps = [(variant, label) for run, _, variant, label in SINGLE if run.startswith("ramp_")]
    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(7.5, 5.5))
    for (variant, label), style in zip(ramps, ["-", "--", ":"]):
        b = bode(single, variant, a.out / f"bode_{variant}.csv")
        ax_m.loglog(b[:, 0], b[:, 1] / 1e3, style, label=label)
        ax_p.semilogx(b[:, 0], b[:, 3], style)
    ax_m.set_ylabel("Stiffness (N/mm)")
    ax_p.set_ylabel("Phase (deg)")
    ax_p.set_xlabel("Frequency (Hz)")
    ax_m.legend(fontsize=8)
    for ax in (ax_m, ax_p):
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Fig. 5 (top), single muscle: dynamic stiffness, force / imposed length, "
                 "at rest (delays exact)", fontsize=10)
    fig.tight_layout()
    fig.savefig(a.out / "fig5_stiffness.png", dpi=110)
    plt.close(fig)

    rows = []
    for key in ("ramp_normal", "ramp_no_RI", "ramp_no_beta"):
        label, d = data[key]
        s, dyn = stiffness(d)
        rows.append((label, s, dyn))
    with open(a.out / "stiffness.csv", "w") as f:
        f.write("condition,static_N_per_mm,dynamic_N_per_mm\n")
        for label, s, dyn in rows:
            f.write(f"{label},{s:.4f},{dyn:.4f}\n")
    print("Stiffness during the ramp-and-hold stretch (He et al. 2001, Fig. 3)")
    print(f"  {'condition':32s} {'static (N/mm)':>14s} {'dynamic (N/mm)':>15s}")
    for label, s, dyn in rows:
        print(f"  {label:32s} {s:14.3f} {dyn:15.3f}")
    print(f"wrote CSVs, fig3.png, fig4.png, fig4_drive.png, fig5_stiffness.png, "
          f"fig5_input.png, fig6.png and stiffness.csv to {a.out}")


if __name__ == "__main__":
    main()
