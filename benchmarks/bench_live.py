"""The live loop against the virtual robot, beside the offline simulation of the same plant and reference.

    python benchmarks/bench_live.py [--robot panda] [--plant mujoco] [--duration 30] [--rates 1000,500]
                                    [--controllers hybrid,ctc,smc] [--load K] [--write docs/results/live.json]

For each rate and controller: `hybridctl serve-robot` (the preset's default perturbed arm, seed 0, on the given
plant, no measurement delay or noise) in its own process, :func:`hybridctl.live.run_live` driving it for
``--duration`` seconds with its defaults (safety layer on, real-time scheduling asked for), and the offline
simulation of the same arm, plant, reference and period from the same start (at rest on the reference's first
point, no disturbance torque, no measurement delay: what the virtual robot does). Per row: the compute time (state
in to torque out) p50 / p99 / p99.9 / max, of it the controller's update (p99.9) and the loop's own overhead
(compute less the update, p50 and p99.9), the missed deadlines, the late commands the robot counted and the periods
it stepped after a stall of its own, and the worst-joint L2 live and offline with their ratio. Before each rate's
runs, the machine's own floor: a bare SCHED_FIFO sleep loop at that rate for the same duration (no controller, no
sockets, no simulation), its wake-up lateness and the periods over 1 and 3 ms. A run the robot or the safety layer
stopped is a row with its reason. ``--load K`` runs the same while K other processes share the cores: each
simulates the Panda offline (the hybrid controller, 1 s at a time, over and over) at normal priority, as a sweep's
workers would; ``--write docs/results/live_loaded.json`` keeps that run apart. ``--write`` keeps it all (and the
provenance) for ``benchmarks/publish.py``, which renders the tables of examples/README.md from it.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np

import hybridctl as hc
from hybridctl.live import UDPRobot, run_live

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _serve(robot: str, plant: str, dt: float, duration: float):
    proc = subprocess.Popen([sys.executable, "-m", "hybridctl.cli", "serve-robot", "--robot", robot, "--plant", plant,
                             "--port", "0", "--dt", repr(dt), "--duration", repr(duration)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    m = re.search(r"udp://127\.0\.0\.1:(\d+)", proc.stdout.readline())
    return proc, f"udp://127.0.0.1:{m.group(1)}"


_SLEEPER = """
import gc, json, os, sys, time
import numpy as np
gc.disable()
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(80))
    fifo = True
except OSError:
    fifo = False
dt, n = float(sys.argv[1]), int(float(sys.argv[2]) / float(sys.argv[1]))
late = np.empty(n)
t0 = time.monotonic()
for k in range(1, n + 1):
    pause = t0 + k * dt - time.monotonic()
    if pause > 0:
        time.sleep(pause)
    late[k - 1] = time.monotonic() - (t0 + k * dt)
print(json.dumps({"sched_fifo": fifo, "p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                  "p99.9": float(np.percentile(late, 99.9)), "max": float(late.max()),
                  "over_1ms": int((late > 1e-3).sum()), "over_3ms": int((late > 3e-3).sum()), "periods": n}))
"""


_LOAD = """
import warnings
warnings.simplefilter("ignore")
import hybridctl as hc
exp = hc.Experiment.from_preset(hc.presets["panda"], 0, T=1.0)
while True:
    exp.run(exp.controller("hybrid"), progress=False)
"""


def start_load(k: int) -> list:
    """K processes of offline simulation, as a sweep's workers would load the machine."""
    return [subprocess.Popen([sys.executable, "-c", _LOAD], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL) for _ in range(k)]


def machine_floor(rate: int, duration: float) -> dict:
    """What the machine alone does to a real-time loop: a bare SCHED_FIFO sleep loop at ``rate`` (no controller,
    no sockets, no simulation) for ``duration`` s, its wake-up lateness against absolute deadlines."""
    import json

    done = subprocess.run([sys.executable, "-c", _SLEEPER, repr(1.0 / rate), repr(duration)], capture_output=True,
                          text=True, timeout=duration + 60, check=True)
    return {"rate": rate, **json.loads(done.stdout)}


def _counter(pattern: str, text: str):
    m = re.search(pattern, text or "")
    return int(m.group(1)) if m else None


def one(preset, name: str, rate: int, duration: float, plant: str) -> dict:
    """One live run and its offline twin."""
    dt = 1.0 / rate
    exp = hc.Experiment.from_preset(preset, 0, T=duration, dt=dt, plant=plant)
    proc, address = _serve(preset.name, plant, dt, duration + 15.0)
    robot = UDPRobot(address, exp.nominal.nq, exp.nominal.nv)
    stop = None
    try:
        r, timing = run_live(robot, exp.controller(name), exp.reference, exp.T, dt=dt, log=lambda *a: None)
    except hc.LiveError as exc:
        r, timing, stop = exc.result, exc.timing, str(exc)
    finally:
        robot.close()
        proc.send_signal(2)  # SIGINT: the robot prints its counters
        out, _ = proc.communicate(timeout=30)
    twin = exp.replace(v0=np.zeros(exp.nominal.nv), disturbance=None)  # as the virtual robot: at rest, undisturbed
    offline = twin.run(twin.controller(name), plant=twin.make_plant(), progress=False)
    granted = dict(timing.pop("realtime", None) or {})
    return {"rate": rate, "controller": name, "completed": stop is None, "stop": stop, "timing": timing,
            "robot": {"late": _counter(r"(\d+) late commands", out), "dropped": _counter(r"(\d+) packets dropped", out),
                      "stalled": _counter(r"(\d+) periods stepped", out)},
            "l2_live": r.l2().tolist(), "l2_offline": offline.l2().tolist(), "realtime": granted}


def _ms(x: float) -> str:
    return f"{1e3 * x:.3f}"


def row(d: dict) -> str:
    t = d["timing"]
    ms = lambda s, k: f"{1e3 * s[k]:.3f}"  # noqa: E731
    c = t["compute"]
    cells = " / ".join(ms(c, k) for k in ("p50", "p99", "p99.9", "max"))
    live, off = max(d["l2_live"]), max(d["l2_offline"])
    rob = d["robot"]
    return (f"| {d['rate']} | {d['controller']} | {cells} | {ms(t['controller'], 'p99.9')} | "
            f"{ms(t['overhead'], 'p50')} / {ms(t['overhead'], 'p99.9')} | {t['missed']} "
            f"({100 * t['missed_fraction']:.2f} %) | {rob['late']} / {rob['stalled']} | {live:.3g} | {off:.3g} | "
            f"{live / off:.2f} | {'completed' if d['completed'] else d['stop']} |")


HEADER = ("| rate [Hz] | controller | compute p50 / p99 / p99.9 / max [ms] | update p99.9 [ms] | loop overhead p50 / "
          "p99.9 [ms] | missed deadlines | robot: late / stalled | L2 live [rad] | L2 offline [rad] | live ÷ offline "
          "| run |\n|---|---|---|---|---|---|---|---|---|---|---|")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="panda")
    ap.add_argument("--plant", default="mujoco")
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--rates", default="1000,500")
    ap.add_argument("--controllers", default="hybrid,ctc,smc")
    ap.add_argument("--load", type=int, default=0, metavar="K",
                    help="K processes of offline simulation share the cores during the runs")
    ap.add_argument("--write", default=None, metavar="JSON", help="keep the rows for benchmarks/publish.py")
    args = ap.parse_args()
    if args.load < 0:
        ap.error(f"--load takes a number of processes >= 0, not {args.load}")
    warnings.simplefilter("ignore")
    prov = _results.provenance(_results.command_line())
    preset = hc.presets[args.robot]
    print(HEADER)
    rows, floors = [], []
    load = start_load(args.load)
    try:
        _runs(args, preset, rows, floors)
    finally:
        for p in load:
            p.kill()
            p.wait()
    if args.write:
        name = Path(args.write).stem
        _results.write(args.write, name, {"robot": args.robot, "plant": args.plant, "duration": args.duration,
                                          "load": {"processes": args.load, "each": "offline Panda simulations, "
                                                   "the hybrid controller, 1 s at a time"},
                                          "rows": rows, "machine_floor": floors}, prov)
    return 0


def _runs(args, preset, rows: list, floors: list) -> None:
    for rate in (int(r) for r in args.rates.split(",")):
        floors.append(machine_floor(rate, args.duration))
        f = floors[-1]
        cells = " / ".join(_ms(f[k]) for k in ("p50", "p99", "p99.9", "max"))
        print(f"| {rate} | (a bare SCHED_FIFO sleep loop) | wake-up lateness {cells} | | | {f['over_1ms']} periods "
              f"over 1 ms, {f['over_3ms']} over 3 ms | | | | | |", flush=True)
        for name in (c for c in args.controllers.split(",") if c):
            rows.append(one(preset, name, rate, args.duration, args.plant))
            print(row(rows[-1]), flush=True)


if __name__ == "__main__":
    sys.exit(main())
