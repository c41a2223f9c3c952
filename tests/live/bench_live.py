#!/usr/bin/env python3
"""Benchmark of live streaming (docs/benchmarks.md, "Live streaming"):

1. the highest sustained frame rate with no sequence gaps over udpm:// on lo
   of a private network namespace, for a C subscriber (lcm-logger) and for
   nm-monitor (Python), the simulator paced by --realtime F at 1 ms samples
   (F * 1000 frames per second of wall time, 2 s of wall time per rate);
2. the simulator's slowdown from streaming at 1 kHz: he2001_single, 10 s
   simulated at 1 ms, best of 7, without LCM and with --lcm udpm / --lcm-log.

Run as root: python3 tests/live/bench_live.py (it re-runs itself in `unshare -n`).
Prints a Markdown section.
"""
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from conftest import BUILD, MONITOR, URL, exe  # noqa: E402

HE = exe("he2001_single")


def inside():
    import lcm
    import nm  # noqa: F401
    out = Path(tempfile.mkdtemp())
    res = {"rates": [], "slowdown": {}}
    for factor in [1, 2, 5, 10, 20, 50, 100, 200]:
        log = out / f"r{factor}.lcmlog"
        logger = subprocess.Popen(["lcm-logger", f"--lcm-url={URL}", "-f", "-c", "nm\\.he2001_single", str(log)],
                                  stdout=subprocess.DEVNULL)
        mon = subprocess.Popen([sys.executable, str(MONITOR), "--lcm", URL, "--channel", "nm.he2001_single",
                                "--until-end", "--duration", "60", "--quiet", "--summary", str(out / "m.json")])
        time.sleep(1.5)
        t0 = time.monotonic()
        sim = subprocess.run([str(HE), "--t-end", str(2 * factor), "--sample", "1ms", "--realtime", str(factor),
                              "--lcm", URL], capture_output=True, text=True)
        wall = time.monotonic() - t0
        mon.wait(timeout=120)
        time.sleep(0.5)
        logger.send_signal(signal.SIGINT)
        logger.wait()
        sent = 2000 * factor + 1
        seqs = [nm.frame_t.decode(e.data).seq for e in lcm.EventLog(str(log), "r") if e.channel == "nm.he2001_single"]
        m = json.loads((out / "m.json").read_text())
        over = [line for line in sim.stderr.splitlines() if "overruns" in line]
        res["rates"].append({"factor": factor, "rate": sent / wall, "sent": sent, "wall": wall,
                             "logger": len(seqs), "logger_dropped": sent - len(set(seqs)),
                             "monitor": m["frames"], "monitor_dropped": m["dropped"] + (sent - 1 - (m["last_seq"] or 0)),
                             "sim": over[0] if over else sim.stderr.strip()})
        print(res["rates"][-1], file=sys.stderr)

    def best(args, n=7):
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            r = subprocess.run([str(HE), "--t-end", "10", "--sample", "1ms", "--out", "/dev/null", *args],
                               capture_output=True)
            times.append(time.perf_counter() - t0)
            assert r.returncode == 0, r.stderr
        return min(times)

    res["slowdown"]["csv only"] = best([])
    res["slowdown"]["--lcm udpm, no subscriber"] = best(["--lcm", URL])
    logger = subprocess.Popen(["lcm-logger", f"--lcm-url={URL}", "-f", str(out / "s.lcmlog")], stdout=subprocess.DEVNULL)
    time.sleep(1)
    res["slowdown"]["--lcm udpm, lcm-logger subscribed"] = best(["--lcm", URL])
    logger.send_signal(signal.SIGINT)
    logger.wait()
    res["slowdown"]["--lcm-log file"] = best(["--lcm-log", str(out / "x.lcmlog")])
    res["slowdown"]["empty run (--t-end 1e-6)"] = min(
        (lambda t0: (subprocess.run([str(HE), "--t-end", "1e-6"], capture_output=True), time.perf_counter() - t0)[1])(
            time.perf_counter()) for _ in range(7))
    print(json.dumps(res))


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--inside":
        inside()
        return
    script = (f"ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && "
              f"exec {sys.executable} {__file__} --inside")
    r = subprocess.run(["unshare", "-n", "sh", "-c", script], capture_output=True, text=True,
                       env={**os.environ, "NM_BUILD_DIR": str(BUILD)})
    sys.stderr.write(r.stderr)
    res = json.loads(r.stdout.strip().splitlines()[-1])
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), "?")
    print(f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} by `tests/live/bench_live.py`.\n")
    print(f"**Machine.** {os.cpu_count()} CPUs, {cpu}; {platform.platform()}; liblcm 1.3.1 (Debian), "
          f"Python lcm 1.5.3.\n")
    print("| --realtime | frames/s sent | lcm-logger received | lost | nm-monitor received | lost | simulator |")
    print("|---|---|---|---|---|---|---|")
    for x in res["rates"]:
        print(f"| {x['factor']} | {x['rate']:.0f} | {x['logger']} / {x['sent']} | {x['logger_dropped']} | "
              f"{x['monitor']} | {x['monitor_dropped']} | {x['sim'].split(';', 1)[-1].strip()} |")
    s = res["slowdown"]
    base = s["csv only"]
    print("\n| he2001_single, 10 s at 1 ms (10001 rows) | wall (best of 7) | vs CSV only |")
    print("|---|---|---|")
    for k, v in s.items():
        print(f"| {k} | {v * 1e3:.1f} ms | {v / base:.2f} |")


if __name__ == "__main__":
    main()
