"""A new user's first try on arms the tests never saw: each URDF through `hybridctl run` (CTC and the hybrid) and
`hybridctl check`, exactly as typed at a shell.

    python benchmarks/arms_tried.py URDF [URDF ...] [--robots talos_arm,...] [--duration 3]
                                    [--write docs/results/arms_tried.json]

Per arm: the first try with no flags; where that is refused, the flags its refusal names (e.g. ``--fix-inertia``,
or ``--floating-base fix`` and ``--lock ...`` in one line), tried once; the worst-joint L2 of CTC and of the hybrid
controller on the default perturbed arm (``run``'s summary.json); and `hybridctl check`'s verdict (Pinocchio
against MuJoCo), with the flag if one was needed. ``--robots`` adds example-robot-data names. The URDFs are the
user's: no file of theirs is copied here.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _results  # noqa: E402

CLI = [sys.executable, "-m", "hybridctl"]
FLAG = re.compile(r"(--(?:fix-inertia|lock-grippers|floating-base(?: \w+)?|mimic \w+|lock [\w,.-]+|srdf \S+))")


def _cli(args: list[str], timeout: float = 600) -> tuple[int, str, str]:
    try:
        done = subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return -1, "", f"timed out after {timeout:g} s"
    return done.returncode, done.stdout, done.stderr


def _last(text: str) -> str:
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return lines[-1] if lines else ""


def _run(source: list[str], controller: str, duration: float, flags: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as d:
        rc, out, err = _cli(["run", *source, *flags, "--controller", controller, "--duration", repr(duration),
                             "--out", d])
        summary = Path(d) / "summary.json"
        if rc == 0 and summary.is_file():
            s = json.loads(summary.read_text())
            return {"rc": 0, "worst_l2": max(s["L2"]), "diverged": bool(s.get("diverged")), "n": len(s["L2"])}
    return {"rc": rc, "message": _last(err) or _last(out)}


def one(source: list[str], label: str, duration: float) -> dict:
    t0 = time.monotonic()
    flags: list[str] = []
    ctc = _run(source, "ctc", duration, flags)
    if ctc["rc"] != 0:
        named = FLAG.findall(ctc.get("message", ""))  # every flag the refusal names (one line may name two)
        if named:
            flags = [part for flag in named for part in flag.split(" ", 1)]
            ctc = {**_run(source, "ctc", duration, flags), "refused_first": ctc["message"]}
    hybrid = _run(source, "hybrid", duration, flags) if ctc["rc"] == 0 else None
    rc, out, err = _cli(["check", *source, *flags])
    verdict = {"rc": rc, "line": _last(out) if rc == 0 else (_last(err) or _last(out))}
    return {"arm": label, "source": source, "flags": flags, "ctc": ctc, "hybrid": hybrid, "check": verdict,
            "wall": time.monotonic() - t0}


def table(rows: list[dict]) -> str:
    out = ["| arm | n | first try | CTC worst L2 [rad] | hybrid worst L2 [rad] | CTC ÷ hybrid | check |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        c, h = r["ctc"], r["hybrid"]
        first = "yes" if not r["flags"] and c["rc"] == 0 else (" ".join(r["flags"]) if c["rc"] == 0 else
                                                              f"refused: {c.get('message', '')}")
        cl = f"{c['worst_l2']:.3g}" if c["rc"] == 0 else "—"
        hl = f"{h['worst_l2']:.3g}" if h and h["rc"] == 0 else ("—" if not h else f"failed: {h.get('message')}")
        ratio = f"{c['worst_l2'] / h['worst_l2']:.3g}" if c["rc"] == 0 and h and h["rc"] == 0 else "—"
        chk = ("passed" if r["check"]["rc"] == 0 else f"refused: {r['check']['line']}" if r["check"]["rc"] == 2
               else f"failed: {r['check']['line']}")
        out.append(f"| {r['arm']} | {c.get('n', '—')} | {first} | {cl} | {hl} | {ratio} | {chk} |")
    return "\n".join(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("urdfs", nargs="*")
    ap.add_argument("--robots", default="", help="example-robot-data names, comma-separated")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--write", default=None, metavar="JSON")
    args = ap.parse_args()
    prov = _results.provenance(_results.command_line())
    rows = []
    for p in args.urdfs:
        rows.append(one(["--urdf", p], Path(p).stem, args.duration))
        print(table(rows[-1:]).splitlines()[-1], flush=True)
    for name in (x for x in args.robots.split(",") if x):
        rows.append(one(["--robot", name], name, args.duration))
        print(table(rows[-1:]).splitlines()[-1], flush=True)
    print(table(rows))
    if args.write:
        _results.write(args.write, "arms_tried", {"duration": args.duration, "rows": rows}, prov)
    return 0


if __name__ == "__main__":
    sys.exit(main())
