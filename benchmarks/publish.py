"""The documents' measured numbers: run the studies that write ``docs/results/*.json``, and render the blocks of
README.md, examples/README.md and docs/design.md from those files.

Run by hand, from the repository root:

    python benchmarks/publish.py --run paper       # hybridctl reproduce + the baselines on the paper's case (~1 min)
    python benchmarks/publish.py --run campaign    # the 200-plant Panda campaign, 2 workers, cold caches (~2 min)
    python benchmarks/publish.py --run tune        # the four tuning studies, 1 worker (~15 min)
    python benchmarks/bench_presets.py --duration 2 --write docs/results/presets.json
    python benchmarks/campaign_unmodelled.py --samples 2 --duration 1 --write docs/results/unmodelled.json
    python benchmarks/bench_live.py --write docs/results/live.json               # 6 live runs of 30 s (~5 min)
    python benchmarks/live_faults.py --write docs/results/live_faults.json      # the fault injections (~1 min)
    python benchmarks/bench_live.py --load 2 --write docs/results/live_loaded.json  # the same, 2 busy processes beside
    python benchmarks/arms_tried.py VENDOR/*.urdf --robots ... --write docs/results/arms_tried.json  # vendor arms
    python benchmarks/publish.py --render          # rewrite every block from the files
    python benchmarks/publish.py --check           # exit 1 if a block differs from its rendering

A block is the text between ``<!-- results: NAME -->`` and ``<!-- /results -->``; ``NAME`` is a key of
:data:`BLOCKS`, whose function renders it from the results files alone (no simulation).
``tests/test_docs_numbers.py`` checks every block, and that the prose outside them quotes no measured number.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import _results  # noqa: E402

ROOT = _results.ROOT
DOCS = ("README.md", "examples/README.md", "docs/design.md")
PAPER_CASE_BASELINES = ("smc", "slotine_li", "pd")


# --- studies: each writes one results file --------------------------------------------------------------------

def _chattering_per_joint(r) -> list:
    import numpy as np

    return (np.mean(np.abs(np.diff(r.tau, axis=0)), axis=0) / r.meta["dt"]).tolist()


def run_paper(path: Path) -> None:
    """``hybridctl reproduce`` (its table1.json as is) and the baselines on the same case, T = 10 s."""
    import hybridctl as hc
    from hybridctl.studies.reproduce import reproduce

    prov = _results.provenance(_results.command_line())
    with tempfile.TemporaryDirectory() as d:
        table = reproduce(Path(d) / "paper")
    exp = hc.Experiment.from_preset(hc.presets["two_link"])
    T = table["settings"]["T"]
    q0, v0, _ = exp.reference(0.0)
    baselines = {}
    warnings.simplefilter("ignore")
    for name in PAPER_CASE_BASELINES:
        for key, e in ((name, exp), (f"{name}_on_ref", exp.replace(q0=q0, v0=v0))):
            r = e.run(e.controller(name, seed=0), T=T, progress=False)
            baselines[key] = {"L2": r.l2().tolist(), "chattering": _chattering_per_joint(r),
                              "q0": r.q[0].tolist(), "T": r.T, "diverged": bool(r.diverged)}
            print(f"  {key:<16s} L2 = {baselines[key]['L2']}")
    _results.write(path, "paper", {"table1": table, "baselines": baselines}, prov)


def run_campaign(path: Path, samples: int = 200, workers: int = 2) -> None:
    """The Panda campaign of examples/README.md, from empty caches (fresh temporary cache folders)."""
    import numpy as np

    prov = _results.provenance(_results.command_line())
    controllers = ["pd", "ctc", "smc", "slotine_li", "hybrid"]
    cfg = {"robot": "panda", "scenario": "panda/default", "controllers": controllers, "samples": samples,
           "duration": 5.0, "seed": 7, "workers": workers, "caches": "cold (fresh temporary folders)"}
    with tempfile.TemporaryDirectory() as d:
        os.environ["HYBRIDCTL_CACHE"] = f"{d}/urdf"
        os.environ["HYBRIDCTL_DESIGN_CACHE"] = f"{d}/designs"
        from hybridctl.studies.campaign import sweep

        t0 = time.perf_counter()
        summary = sweep(f"{d}/sweep", robot="panda", controllers=controllers, samples=samples, duration=5.0,
                        seed=7, workers=workers, progress=False, log=lambda *a: None)
        wall = time.perf_counter() - t0
        records = [json.loads(line) for line in Path(f"{d}/sweep/samples.jsonl").read_text().splitlines() if line]
    per_sample = {}
    for c in controllers:
        rs = sorted((r for r in records if r["controller"] == c and r.get("status") == "ok"),
                    key=lambda r: r["sample"])
        per_sample[c] = {"sample": [r["sample"] for r in rs], "worst_l2": [float(np.max(r["L2"])) for r in rs],
                         "chattering": [float(r["chattering"]) for r in rs]}
    _results.write(path, "campaign", {"config": cfg, "summary": summary, "per_sample": per_sample, "wall": wall},
                   prov)


TUNE_STUDIES = {  # name: (scenario, controllers, tune_gains), the four studies of examples/README.md
    "default-own": ("default", ("smc", "slotine_li", "hybrid"), False),
    "default-gains": ("default", ("ctc", "smc", "slotine_li", "hybrid"), True),
    "noisy-own": ("noisy", ("smc", "slotine_li", "hybrid"), False),
    "noisy-gains": ("noisy", ("ctc", "smc", "slotine_li", "hybrid"), True),
}


def run_tune(path: Path, workers: int = 1) -> None:
    """The four equal-budget ``hybridctl tune`` studies on the Panda (1 local worker: a quarter of an hour)."""
    from hybridctl.studies.tune import tune

    prov = _results.provenance(_results.command_line())
    studies = {}
    with tempfile.TemporaryDirectory() as d:
        for name, (scenario, controllers, gains) in TUNE_STUDIES.items():
            t0 = time.perf_counter()
            res = tune(f"{d}/{name}", robot="panda", controllers=controllers, trials=20, train_plants=4,
                       test_plants=12, sampler_seeds=3, duration=1.0, seed=0, scenario=scenario, tune_gains=gains,
                       workers=workers, log=lambda *a: None)
            res.pop("params_file", None)
            for r in res["controllers"].values():
                r.pop("params_file", None)
            studies[name] = {"results": res, "wall": time.perf_counter() - t0}
            print(f"  {name}: {res['runs']} runs, {studies[name]['wall']:.0f} s", flush=True)
    _results.write(path, "tune", {"studies": studies, "workers": workers}, prov)


STUDIES = {"paper": run_paper, "campaign": run_campaign, "tune": run_tune}


# --- blocks: rendered from the results files ------------------------------------------------------------------

BLOCKS: dict = {}

MARK = re.compile(r"<!-- results: (?P<name>[\w-]+) -->\n(?P<body>.*?)<!-- /results -->", re.S)


def blocks(text: str):
    """(name, body, span) of every block of a document, in order."""
    return [(m["name"], m["body"], m.span("body")) for m in MARK.finditer(text)]


def wrap(text: str, width: int = 115) -> str:
    """Prose of a block as the documents write it: lines of at most ``width`` characters."""
    import textwrap

    return "\n".join(textwrap.fill(par, width, break_long_words=False, break_on_hyphens=False)
                     for par in text.strip("\n").split("\n"))


def render(name: str) -> str:
    return BLOCKS[name]().rstrip("\n") + "\n"


def rendered(text: str) -> str:
    """The document with every block rendered anew."""
    return MARK.sub(lambda m: f"<!-- results: {m['name']} -->\n{render(m['name'])}<!-- /results -->", text)



# --- formatting -------------------------------------------------------------------------------------------------

_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def sci(x: float, digits: int = 2) -> str:
    """x as 5.5·10⁶ when |x| ≥ 10⁴, else to the unit ('573')."""
    if abs(x) < 1e4:
        return f"{x:.0f}"
    m, e = f"{x:.{digits - 1}e}".split("e")
    return f"{m}·10{str(int(e)).translate(_SUP)}"


def g(x: float, digits: int = 2) -> str:
    """x to ``digits`` significant digits, as 5.0e-5 below 10⁻³."""
    if abs(x) >= 1e-3 or x == 0:
        return f"{x:.{digits}g}"
    m, e = f"{x:.{digits - 1}e}".split("e")
    return f"{m}e{int(e)}"


def l2(x: float) -> str:
    """An L2 of the paper's tables: 4 decimals, or 3 significant digits below 10⁻³ rad."""
    return f"{x:.4f}" if x >= 1e-3 else f"{x:.3g}"


def times(x: float) -> str:
    """A ratio as printed with ×: 3 significant digits, no exponent ('9680', '1.15', '14')."""
    return f"{x:.3g}" if x < 1e3 else f"{round(x, -int(f'{x:e}'.split('e')[1]) + 2):.0f}"


def source(*names: str) -> str:
    """The provenance line of a block: which file, which run."""
    parts = []
    for n in names:
        pv = _results.load(n)["provenance"]
        parts.append(f"`docs/results/{n}.json` (`{pv['command']}`, commit {pv['commit'][:7]}"
                     f"{' + changes' if pv.get('uncommitted_changes') else ''}, {pv['date'][:10]}, "
                     f"{pv['cores']} cores, Python {pv['python']}, Pinocchio {pv['pinocchio']})")
    return wrap("Measured: " + "; ".join(parts) + ".")


def block(fn):
    BLOCKS[fn.__name__.replace("_", "-")] = fn
    return fn


# --- the paper's two-link case (README.md, docs/design.md) --------------------------------------------------------

def _paper():
    d = _results.load("paper")["data"]
    cases = dict(d["table1"]["cases"])
    cases.update(d["baselines"])
    return d, cases


PAPER_ROWS = (
    ("ctc", "CTC (Case 1)"),
    ("hybrid_paper", "hybrid, exactly as printed (Case 2)"),
    ("hybrid_designed", "hybrid, designed configuration (Case 2b, the default)"),
    ("hybrid_sign", "the same with the printed sgn switching (Case 2c)"),
    ("floor", "CTC with a perfect model (exact model, no disturbance)"),
    ("smc", "sliding mode on CTC (`smc`)"),
    ("slotine_li", "Slotine–Li (`slotine_li`)"),
    ("pd", "PD + gravity (`pd`)"),
    ("ctc_on_ref", "CTC, started on the reference"),
    ("hybrid_designed_on_ref", "hybrid designed, started on the reference"),
    ("smc_on_ref", "`smc`, started on the reference"),
)


@block
def paper_table() -> str:
    d, c = _paper()
    ch0 = sum(c["ctc"]["chattering"])
    lines = ["| case | L2(e1) [rad] | L2(e2) [rad] | chattering [N·m/s] (× CTC) |", "|---|---|---|---|"]
    for key, label in PAPER_ROWS:
        v = c[key]
        ch = sum(v["chattering"])
        lines.append(f"| {label} | {l2(v['L2'][0])} | {l2(v['L2'][1])} | {sci(ch)} (×{times(ch / ch0)}) |")
    return "\n".join(lines) + "\n\n" + source("paper") + "\n"


def _ratio(c, a, b, j):
    return c[a]["L2"][j] / c[b]["L2"][j]


@block
def paper_findings() -> str:
    d, c = _paper()
    sd = c["hybrid_designed"]["seeds"]
    ch = {k: sum(v["chattering"]) for k, v in c.items()}
    f, s, p = c["floor"]["L2"], c["smc"]["L2"], c["pd"]["L2"]
    hd = c["hybrid_designed"]["L2"]
    # the wording below states these orderings: fail rather than print a sentence the numbers contradict
    assert s[1] < f[1] and all(p[j] < f[j] for j in (0, 1)) and hd[1] > f[1], (s, p, hd, f)
    on_ref = [_ratio(c, "ctc_on_ref", "hybrid_designed_on_ref", j) for j in (0, 1)]
    smc_ref = [_ratio(c, "ctc_on_ref", "smc_on_ref", j) for j in (0, 1)]
    sign_dev = max(abs(c["hybrid_sign"]["L2"][j] / hd[j] - 1) for j in (0, 1))
    rd = [_ratio(c, "hybrid_designed", "ctc", j) for j in (0, 1)]
    return wrap(
        f"The designed configuration is below CTC on both joints for seed 0 ({rd[0]:.3f} / {rd[1]:.4f} of its L2) "
        f"at {ch['hybrid_designed'] / ch['ctc']:.2f}× its chattering; over the network's seeds 0–{sd['n'] - 1} its "
        f"joint-2 L2 is {sd['min'][1]:.4f}–{sd['max'][1]:.4f} against CTC's {c['ctc']['L2'][1]:.4f}, so on that "
        f"joint the gain is within the seed spread, and it stays above CTC with a perfect model ({f[0]:.4f} / "
        f"{f[1]:.4f} rad). That row is not a lower bound. Sliding mode on CTC goes below it on joint 2 "
        f"({s[0]:.4f} / {s[1]:.4f} rad: {_ratio(c, 'smc', 'ctc', 1):.2f} of CTC's L2 and "
        f"{_ratio(c, 'smc', 'floor', 1):.2f} of the perfect-model CTC's on joint 2, at {ch['smc'] / ch['ctc']:.2f}× "
        f"CTC's chattering), and the period-limited `pd` on both joints ({p[0]:.4f} / {p[1]:.4f} rad) at "
        f"{ch['pd'] / ch['ctc']:.1f}× CTC's chattering. Started on the reference, the designed hybrid cuts CTC's "
        f"L2 by {on_ref[0]:.0f}× and {on_ref[1]:.0f}×, and `smc` by {smc_ref[0]:.0f}× and {smc_ref[1]:.0f}×. "
        f"The printed sgn switching "
        f"(Case 2c) tracks the same as the boundary layer to {100 * sign_dev:.1f} % and chatters "
        f"{ch['hybrid_sign'] / ch['hybrid_designed']:.0f}× more: smooth and accurate are not in conflict. The "
        f"printed P violates (17): the largest eigenvalue of its left side is "
        f"{d['table1']['hinf']['hybrid_paper']['residual_17']:.0f}.\n")





# --- docs/design.md ---------------------------------------------------------------------------------------------

@block
def design_printed() -> str:
    _, c = _paper()
    h, k = c["hybrid_paper"]["L2"], c["ctc"]["L2"]
    return wrap(f"the printed configuration gives L2 = {h[0]:.4f} / {h[1]:.4f} rad against CTC's {k[0]:.4f} / "
                f"{k[1]:.4f} rad.") + "\n\n" + source("paper") + "\n"


@block
def design_switch() -> str:
    _, c = _paper()
    hd, hs = c["hybrid_designed"], c["hybrid_sign"]
    return wrap(f"the boundary layer gives L2 = {hd['L2'][0]:.4f} / {hd['L2'][1]:.4f} rad at "
                f"{sci(sum(hd['chattering']))} N·m/s of torque chattering, sgn {hs['L2'][0]:.4f} / "
                f"{hs['L2'][1]:.4f} rad at {sci(sum(hs['chattering']))} N·m/s (Case 2c).") + "\n"


@block
def design_perfect_model() -> str:
    d, c = _paper()
    rows = (("ctc", "CTC (Case 1)"), ("hybrid_designed", "hybrid, designed (Case 2b)"),
            ("floor", "CTC with a perfect model (exact model, no disturbance)"), ("smc", "sliding mode on CTC (`smc`)"),
            ("pd", "PD + gravity (`pd`)"), ("ctc_on_ref", "CTC, started on the reference"),
            ("hybrid_designed_on_ref", "hybrid designed, started on the reference"))
    lines = ["| case | L2(e1) | L2(e2) |", "|---|---|---|"]
    lines += [f"| {label} | {l2(c[k]['L2'][0])} | {l2(c[k]['L2'][1])} |" for k, label in rows]
    f, k, s = c["floor"]["L2"], c["ctc"]["L2"], c["smc"]["L2"]
    assert s[1] < f[1]
    on_ref = [c["ctc_on_ref"]["L2"][j] / c["hybrid_designed_on_ref"]["L2"][j] for j in (0, 1)]
    text = (f"CTC with a perfect model is {f[1] / k[1]:.3f} of CTC's L2 on joint 2, the designed hybrid "
            f"{c['hybrid_designed']['L2'][1] / k[1]:.4f}; sliding mode on CTC is {s[1] / k[1]:.3f}, below the "
            f"perfect-model CTC, and `pd` {c['pd']['L2'][1] / k[1]:.3f} (at "
            f"{sum(c['pd']['chattering']) / sum(c['ctc']['chattering']):.0f}× CTC's chattering). Started on the "
            f"reference, the designed hybrid cuts CTC's L2 by {on_ref[0]:.0f}× and {on_ref[1]:.0f}×.")
    return "\n".join(lines) + "\n\n" + wrap(text) + "\n\n" + source("paper") + "\n"


@block
def design_designed() -> str:
    import numpy as np

    _, c = _paper()
    ps = _results.load("campaign")["data"]["per_sample"]
    med = {k: float(np.median(v["worst_l2"])) for k, v in ps.items()}
    assert med["smc"] < med["hybrid"] < med["ctc"]
    hd = c["hybrid_designed"]["L2"]
    return wrap(f"designed {hd[0]:.4f} / {hd[1]:.4f} rad on the paper's case. Over 200 sampled Panda plants the "
                f"hybrid cuts CTC's median worst-joint L2 {med['ctc'] / med['hybrid']:.0f}×, and sliding mode on "
                f"CTC {med['ctc'] / med['smc']:.0f}×.") + "\n\n" + source("paper", "campaign") + "\n"


@block
def design_p_rules() -> str:
    d, _ = _paper()
    lines = ["| objective | sliding rate [1/s] | L2(e1) [rad] | L2(e2) [rad] |", "|---|---|---|---|"]
    for rule, row in d["table1"]["p_selection"].items():
        lines.append(f"| `{rule}` | {row['sliding_rate'][0]:.3f} | {row['L2'][0]:.4f} | {row['L2'][1]:.4f} |")
    return "\n".join(lines) + "\n\n" + source("paper") + "\n"


# --- examples/README.md: the presets' default runs ------------------------------------------------------------

def _presets():
    rows = _results.load("presets")["data"]["rows"]
    return {(r["preset"], r["controller"]): r for r in rows}, rows


def _span(values, fmt) -> str:
    lo, hi = min(values), max(values)
    return fmt(lo) if fmt(lo) == fmt(hi) else f"{fmt(lo)}–{fmt(hi)}"


@block
def presets_table() -> str:
    import bench_presets

    pv = _results.load("presets")["provenance"]
    _, rows = _presets()
    return (bench_presets.HEADER + "\n" + "\n".join(bench_presets.row_md(r) for r in rows) + "\n\n"
            + wrap(source("presets").replace("\n", " ") + f" Build and wall times are of that machine at that "
                   f"date (load average {pv['load_average'][0]:g}); L2 and chattering do not depend on it.") + "\n")


@block
def presets_notes() -> str:
    by, rows = _presets()
    arms = sorted({r["preset"] for r in rows} - {"two_link"})
    others = [r for r in rows if r["preset"] in arms and r["controller"] != "ctc"]
    l2r = [r["l2"] / r["l2_ctc"] for r in others]
    chr_ = [r["chattering"] / r["chattering_ctc"] for r in others]
    assert max(l2r) <= 1 and max(chr_) <= 3 and sum(r["clamped"] for r in rows if r["preset"] in arms) == 0
    hyb = [by[a, "hybrid"] for a in arms]
    pd = [by[a, "pd"] for a in arms]
    tl = {c: by["two_link", c] for c in ("ctc", "hybrid", "pd", "smc", "slotine_li")}
    z1s, z1c = by["z1", "slotine_li"]["l2_per_joint"], by["z1", "ctc"]["l2_per_joint"]
    xs, xc = by["xarm7", "slotine_li"]["l2_per_joint"], by["xarm7", "ctc"]["l2_per_joint"]
    _, c = _paper()

    def rel(key, ctrl):
        return c[ctrl]["L2"][key] / c["ctc"]["L2"][key]

    lines = [
        f"* On the six arms, which start on their reference, every controller's worst-joint L2 is at most "
        f"{max(l2r):.2f}× CTC's, at most {max(chr_):.1f}× CTC's chattering, without clamping (issue 15's "
        f"target: L2 at most CTC's, chattering at most 3× CTC's); the hybrid controller cuts CTC's worst-joint L2 "
        f"by {_span([1 / (r['l2'] / r['l2_ctc']) for r in hyb], lambda x: f'{x:.0f}')}× at "
        f"{_span([r['chattering'] / r['chattering_ctc'] for r in hyb], lambda x: f'{x:.2f}')}× CTC's chattering, "
        f"and the period-limited `pd` is {_span([r['l2'] / r['l2_ctc'] for r in pd], lambda x: f'{x:.2f}')}× CTC's "
        f"worst joint at {_span([r['chattering'] / r['chattering_ctc'] for r in pd], lambda x: f'{x:.1f}')}× its "
        f"chattering.",
        f"* On the paper's two-link case, over these 2 s, `pd` is {tl['pd']['l2'] / tl['ctc']['l2']:.2f}× CTC's "
        f"worst joint at {tl['pd']['chattering'] / tl['ctc']['chattering']:.0f}× its chattering, the hybrid "
        f"{tl['hybrid']['l2'] / tl['ctc']['l2']:.2f}× and `slotine_li` {tl['slotine_li']['l2'] / tl['ctc']['l2']:.2f}×"
        f", `smc` {tl['smc']['l2'] / tl['ctc']['l2']:.2f}×. Over the paper's 10 s (`docs/results/paper.json`) the "
        f"hybrid is {rel(0, 'hybrid_designed'):.3f} / {rel(1, 'hybrid_designed'):.4f} of CTC's L2 per joint, "
        f"`smc` {rel(0, 'smc'):.3f} / {rel(1, 'smc'):.3f}, `slotine_li` {rel(0, 'slotine_li'):.3f} / "
        f"{rel(1, 'slotine_li'):.3f} and `pd` {rel(0, 'pd'):.3f} / {rel(1, 'pd'):.3f}.",
        f"* `slotine_li`'s per-joint errors are uneven: on Z1, joint 1 (the base yaw, no gravity, where CTC's L2 is "
        f"{z1c[0] * 1e3:.1f} mrad) is {z1s[0] / z1c[0]:.1f}× CTC's and joint 2 {z1s[1] / z1c[1]:.1f}×, while the "
        f"worst joint is {by['z1', 'slotine_li']['l2'] / by['z1', 'ctc']['l2']:.2f}× CTC's; on xArm 7 joints 4 "
        f"and 5 are {xs[3] / xc[3]:.1f}× and {xs[4] / xc[4]:.1f}×.",
    ]
    return "\n".join(wrap(x).replace("\n", "\n  ") for x in lines) + "\n"


# --- examples/README.md: the 200-plant campaign ---------------------------------------------------------------

@block
def campaign_table() -> str:
    d = _results.load("campaign")["data"]

    def fmt(v):
        return ", ".join(f"{x:.3g}" for x in v)

    lines = [wrap("L2 [rad] per joint; max abs e [rad] over all joints; RMS τ [N·m] and chattering = mean "
                  "|Δτ|/dt [N·m/s], medians over the samples."), "",
             "| controller | runs | L2 median | L2 p95 | L2 worst | max abs e (median / worst) | RMS τ | chattering "
             "| diverged | errors | saturated |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in d["config"]["controllers"]:  # the command's order (the file's keys are sorted)
        st = d["summary"]["controllers"][name]
        lines.append(f"| `{name}` | {st['runs']} | {fmt(st['L2_median'])} | {fmt(st['L2_p95'])} | "
                     f"{fmt(st['L2_worst'])} | {st['max_abs_error_median']:.3g} / {st['max_abs_error_worst']:.3g} | "
                     f"{st['rms_torque_median']:.4g} | {st['chattering_median']:.4g} | {st['diverged']} "
                     f"({st['diverged_fraction']:.0%}) | {st['errors']} ({st['error_fraction']:.0%}) | "
                     f"{st['saturated_fraction']:.0%} |")
    return "\n".join(lines) + "\n"


@block
def campaign_findings() -> str:
    import numpy as np

    res = _results.load("campaign")
    d, pv = res["data"], res["provenance"]
    ps = d["per_sample"]
    assert all(ps[c]["sample"] == ps["ctc"]["sample"] for c in ps)
    ctc_l2, ctc_ch = np.array(ps["ctc"]["worst_l2"]), np.array(ps["ctc"]["chattering"])
    med = {c: float(np.median(ps[c]["worst_l2"])) for c in ps}
    chm = {c: float(np.median(ps[c]["chattering"])) / float(np.median(ctc_ch)) for c in ps}
    order = sorted((c for c in ps if c != "ctc"), key=med.get)
    worst = {c: float(np.max(np.array(ps[c]["worst_l2"]) / ctc_l2)) for c in order}
    chmax = {c: float(np.max(np.array(ps[c]["chattering"]) / ctc_ch)) for c in order}
    below = all(worst[c] < 1 for c in order)
    cfg = d["config"]
    text = [
        f"The {cfg['samples'] * len(cfg['controllers'])} runs took {d['wall']:.0f} s on {cfg['workers']} local "
        f"workers from empty caches ({pv['cores']}-core machine, {pv['date'][:10]}, load average "
        f"{pv['load_average'][0]:g} at the start). The median worst-joint L2 over the samples (each sample's "
        f"largest joint L2), and in brackets CTC's over it: "
        + ", ".join(f"`{c}` {med[c]:.3g} rad ({med['ctc'] / med[c]:.3g}×)" for c in order)
        + f", `ctc` {med['ctc']:.3g} rad, at " + ", ".join(f"{chm[c]:.2f}×" for c in order)
        + " CTC's median chattering. Sample by sample, against CTC on the same plant, "
        + ("every controller's worst joint is below CTC's on all of them" if below else
           "not every controller's worst joint is below CTC's")
        + " (largest ratios: " + ", ".join(f"{c} {worst[c]:.2g}" for c in order)
        + "), and its chattering at most " + ", ".join(f"{chmax[c]:.2f}× CTC's ({c})" for c in order) + ".",
    ]
    return wrap("\n".join(text)) + "\n\n" + source("campaign") + "\n"


# --- examples/README.md: rigid against unmodelled joint dynamics ----------------------------------------------

def _unmodelled():
    d = _results.load("unmodelled")["data"]
    return d, {(r["preset"], r["controller"]): r for r in d["rows"]}


@block
def unmodelled_table() -> str:
    import campaign_unmodelled

    d, _ = _unmodelled()
    head = (f"{d['samples']} plants per preset (seed {d['seed']}), {d['duration']:g} s at 1 kHz, medians over the "
            f"plants; wall {d['wall']:.0f} s on {d['workers']} workers.")
    return (head + "\n\n" + campaign_unmodelled.HEADER + "\n"
            + "\n".join(campaign_unmodelled.row_md(r) for r in d["rows"]) + "\n\n" + source("unmodelled") + "\n")


@block
def unmodelled_findings() -> str:
    d, by = _unmodelled()

    def loss(a, c):
        return by[a, c]["l2_unmodelled"] / by[a, c]["l2_rigid"]

    def u(a, c):
        return by[a, c]["l2_unmodelled"]

    ctrls = sorted({c for _, c in by})
    pan = [c for c in ctrls if ("panda", c) in by]
    best_rigid = min(pan, key=lambda c: by["panda", c]["l2_rigid"])
    best_unm = min(pan, key=lambda c: u("panda", c))
    assert best_rigid == "smc" and best_unm == "hybrid", (best_rigid, best_unm)
    for arm in ("ur5", "talos_arm"):
        assert min((u(a, c), c) for a, c in by if a == arm)[1] == "hybrid", arm
    wrists = ("kinova", "xarm7", "z1")
    stuck = [by[a, c]["l2_unmodelled"] for a in wrists for c in ctrls if (a, c) in by and c != "slotine_li"]
    six = [r for r in d["rows"] if r["preset"] != "two_link"]
    ch_ctc = {a: by[a, "ctc"]["chattering_unmodelled"] for a in {r["preset"] for r in six}}
    chr_ = sorted(((r["chattering_unmodelled"] / ch_ctc[r["preset"]], r["preset"], r["controller"]) for r in six),
                  reverse=True)
    top, rest = chr_[0], chr_[1]
    lines = [
        f"* **Panda (identified friction)**: everything loses, and the ranking changes. Sliding mode on CTC, the "
        f"most accurate rigid controller ({g(by['panda', 'smc']['l2_rigid'])} rad), loses "
        f"{loss('panda', 'smc'):.0f}× ({g(u('panda', 'smc'))} rad); the hybrid controller loses "
        f"{loss('panda', 'hybrid'):.1f}× and is the most accurate under friction ({g(u('panda', 'hybrid'))} rad, "
        f"{u('panda', 'smc') / u('panda', 'hybrid'):.0f}× below smc and "
        f"{u('panda', 'ctc') / u('panda', 'hybrid'):.0f}× "
        f"below CTC, which loses {loss('panda', 'ctc'):.1f}×). The stiff, period-limited pd loses only "
        f"{loss('panda', 'pd'):.2f}× ({g(u('panda', 'pd'))} rad).",
        f"* **UR5 and TALOS**: the hybrid controller is the most accurate under the assumed dynamics "
        f"({g(u('ur5', 'hybrid'))} and {g(u('talos_arm', 'hybrid'))} rad); Slotine–Li's error on the UR5 changes by "
        f"{loss('ur5', 'slotine_li'):.2f}×.",
        f"* **Kinova, xArm 7 and Z1**: nearly every controller's worst joint is the wrist held still by the assumed "
        f"friction, at {_span(stuck, g)} rad. Slotine–Li, whose adaptive law integrates the error, "
        f"reaches {g(u('kinova', 'slotine_li'))} rad on the Kinova, {g(u('z1', 'slotine_li'))} on the Z1 and "
        f"{g(u('xarm7', 'slotine_li'))} on the xArm 7.",
        f"* Under the unmodelled dynamics, on the six arms, the largest chattering against CTC's on the same arm is "
        f"{top[0]:.1f}× ({top[2]} on {top[1]}), the next {rest[0]:.1f}× ({rest[2]} on {rest[1]}).",
    ]
    return "\n".join(wrap(x).replace("\n", "\n  ") for x in lines) + "\n"



# --- examples/README.md: arms the tests never saw ----------------------------------------------------------------

@block
def arms_tried() -> str:
    """A new user's first try on vendor URDFs and example-robot-data arms (``benchmarks/arms_tried.py``)."""
    d = _results.load("arms_tried")
    rows, pv = d["data"]["rows"], d["provenance"]
    lines = ["| arm | source | n | first try | CTC worst-joint L2 [rad] | hybrid worst-joint L2 [rad] | CTC ÷ hybrid "
             "| check |", "|---|---|---|---|---|---|---|---|"]
    ran = []
    for r in rows:
        c, h = r["ctc"], r["hybrid"]
        src = "URDF" if r["source"][0] == "--urdf" else "example-robot-data"
        if c["rc"] != 0:
            why = c["message"].split("error: ", 1)[-1]
            why = re.sub(r"'[^']*\.urdf' ", "", why).split(":")[0]
            lines.append(f"| {r['arm']} | {src} | — | refused: {why} | — | — | — | refused alike |")
            continue
        first = "yes" if not r["flags"] else "with `" + " ".join(r["flags"]) + "`"
        ratio = c["worst_l2"] / h["worst_l2"]
        ran.append(ratio)
        check = "passed" if r["check"]["rc"] == 0 else "failed: " + r["check"]["line"]
        lines.append(f"| {r['arm']} | {src} | {c['n']} | {first} | {g(c['worst_l2'], 3)} | {g(h['worst_l2'], 3)} "
                     f"| {ratio:.0f}× | {check} |")
    refused = len(rows) - len(ran)
    checked = sum(r["check"]["rc"] == 0 for r in rows)
    urdfs = sum(r["source"][0] == "--urdf" for r in rows)
    summary = wrap(f"{len(rows)} arms ({urdfs} vendor URDFs, {len(rows) - urdfs} example-robot-data robots that are "
                   f"not presets), {d['data']['duration']:g} s of the default reference on the default perturbed arm, "
                   f"as typed at a shell: {len(ran)} ran, the hybrid's worst joint {min(ran):.0f}–{max(ran):.0f}× "
                   f"below CTC's; `hybridctl check` passed {checked}; {refused} files were refused in one line because "
                   f"they carry no inertial data. The whole took {sum(r['wall'] for r in rows) / 60:.0f} min.")
    cmd = re.sub(r"(\S*/[\w-]+\.urdf )+", "VENDOR/*.urdf ", pv["command"] + " ", count=1).strip()
    prov = wrap(f"Measured: `docs/results/arms_tried.json` (`{cmd}`, commit {pv['commit'][:7]}, {pv['date'][:10]}, "
                f"{pv['cores']} cores, Python {pv['python']}, Pinocchio {pv['pinocchio']}).")
    return summary + "\n\n" + "\n".join(lines) + "\n\n" + prov + "\n"


# --- examples/README.md: the live loop against the virtual robot ---------------------------------------------------

LIVE_TARGETS = {"compute_p999": 0.5e-3, "missed": 0.001, "ratio": 1.5}  # issue 26's, at 1 kHz


def _ms(x: float) -> str:
    return f"{1e3 * x:.3f}"


def _live_rows(d: dict) -> list:
    """The live benchmark's table, a row per rate and controller."""
    lines = ["| rate [Hz] | controller | compute p50 / p99 / p99.9 / max [ms] | update p99.9 [ms] | loop overhead "
             "p50 / p99.9 [ms] | missed | robot: late / stalled | worst-joint L2 live / offline [rad] | live ÷ "
             "offline | run |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        t, rob = r["timing"], r["robot"]
        c = " / ".join(_ms(t["compute"][k]) for k in ("p50", "p99", "p99.9", "max"))
        live, off = max(r["l2_live"]), max(r["l2_offline"])
        lines.append(f"| {r['rate']} | {r['controller']} | {c}"
                     f" | {_ms(t['controller']['p99.9'])} | {_ms(t['overhead']['p50'])} / {_ms(t['overhead']['p99.9'])}"
                     f" | {t['missed']} ({100 * t['missed_fraction']:.2f} %) | {rob['late']} / {rob['stalled']} | "
                     f"{g(live, 3)} / {g(off, 3)} | {live / off:.2f} | "
                     f"{'completed' if r['completed'] else 'stopped after ' + _stopped_at(r)} |")
    return lines


def _stopped_at(r: dict) -> str:
    """Where and why a live run was stopped, in the record's words."""
    m = re.match(r"the live run stopped after (\d+) of (\d+) periods: (.*)", r["stop"] or "")
    return f"{int(m[1]) / r['rate']:.1f} s: {m[3]}" if m else r["stop"]


def _live_verdicts(d: dict) -> str:
    """Each rate's runs against issue 26's targets."""
    out = []
    for rate in dict.fromkeys(r["rate"] for r in d["rows"]):
        met, missed = [], []
        for r in (r for r in d["rows"] if r["rate"] == rate):
            t = r["timing"]
            ok = (r["completed"] and t["compute"]["p99.9"] <= LIVE_TARGETS["compute_p999"]
                  and t["missed_fraction"] <= LIVE_TARGETS["missed"]
                  and max(r["l2_live"]) <= LIVE_TARGETS["ratio"] * max(r["l2_offline"]))
            (met if ok else missed).append(r["controller"])
        part = f"at {rate} Hz, {' and '.join(met) or 'none'} {'meet' if len(met) != 1 else 'meets'} them"
        out.append(part + (f" ({' and '.join(missed)} not)" if missed else ""))
    return "; ".join(out)


@block
def live_table() -> str:
    d = _results.load("live")["data"]
    lines = [wrap(f"{d['robot'].capitalize()}, {d['plant']} plant, {d['duration']:g} s per run. Compute: state in to "
                  "torque out, of it the controller's update and the loop's own overhead (compute less the update), "
                  "per period; missed: periods without a command on time (late, or a state read too late to answer); "
                  "robot: the late commands the virtual robot counted, and the periods it stepped after a stall of "
                  "its own."), ""] + _live_rows(d)
    rt = d["rows"][0]["realtime"]
    floors = "; ".join(f"at {f['rate']} Hz, woke up {_ms(f['p99.9'])} ms late at p99.9 and {_ms(f['max'])} ms at "
                       f"most, {f['over_1ms']} of {f['periods']} periods over 1 ms and {f['over_3ms']} over 3 ms"
                       for f in d.get("machine_floor", []))
    lines += ["", wrap(f"Against the targets (compute p99.9 ≤ 0.5 ms, missed ≤ 0.1 %, worst-joint L2 within 1.5× of "
                       f"the offline run), in this run: {_live_verdicts(d)}. Granted to the loop: "
                       f"SCHED_FIFO priority {rt['sched_fifo']}, CPU pinning {rt['cpu'] or 'not asked for'}, "
                       f"garbage collector {rt['gc']}. "
                       f"The machine's own floor, measured before each rate's runs for as long: a bare SCHED_FIFO "
                       f"sleep loop with no controller, sockets or simulation {floors}."),
              "", source("live")]
    return "\n".join(lines) + "\n"


@block
def live_loaded() -> str:
    """The same benchmark run while other processes shared the two cores (``bench_live.py --load K``)."""
    d = _results.load("live_loaded")
    data = d["data"]
    load = data["load"]
    done = sum(r["completed"] for r in data["rows"])
    floors = "; ".join(f"at {f['rate']} Hz the bare sleep loop woke up {_ms(f['p99.9'])} ms late at p99.9 and "
                       f"{_ms(f['max'])} ms at most, {f['over_1ms']} of {f['periods']} periods over 1 ms"
                       for f in data.get("machine_floor", []))
    lines = [wrap(f"The same benchmark while {load['processes']} other processes shared the two cores (each: "
                  f"{load['each']}, at normal priority, while the loop and the robot ran at SCHED_FIFO priority): "
                  f"{done} of {len(data['rows'])} runs completed. Against the targets: {_live_verdicts(data)}. "
                  f"Under this load {floors}."), ""] + _live_rows(data)
    return "\n".join(lines) + "\n\n" + source("live_loaded") + "\n"


@block
def live_faults() -> str:
    d = _results.load("live_faults")["data"]
    lines = ["| fault (injected at t = 1 s) | stopped by | why (the record's words) | stop took [s] | fastest joint "
             "at the end [rad/s] |", "|---|---|---|---|---|"]
    for r in d["rows"]:
        if r["fault"] == "silent":
            who = f"the robot's watchdog, {r['periods_to_brake']} periods after the last command"
            why = r["message"]
        else:
            who = {"safety": "the safety layer", "interrupted": "the safety layer (Ctrl-C)",
                   "silent": "the loop (no state)", "robot braked": "the robot"}.get(r["stopped_by"], r["stopped_by"])
            why = r["safety_fault"] or r["message"].split(": ", 1)[-1]
        took = "—" if r.get("stop_took") is None else f"{r['stop_took']:.2f}"
        end = "—" if r.get("end_speed") is None else g(r["end_speed"], 2)
        lines.append(f"| {r['what']} | {who} | {why} | {took} | {end} |")
    return "\n".join(lines) + "\n\n" + source("live_faults") + "\n"


# --- examples/README.md and README.md: the tuning studies -------------------------------------------------------

TUNE_LABELS = {
    "default-own": "Own terms only, gains fixed at Kp = 100, Kv = 50",
    "default-gains": "Feedback gains tuned too",
    "noisy-own": "Sensor noise, own terms only",
    "noisy-gains": "Sensor noise, feedback gains tuned too",
}


def _tune():
    return _results.load("tune")["data"]["studies"]


def _pct(x: float) -> str:
    return f"{x:.0%}"


def tune_table(name: str) -> str:
    st = _tune()[name]
    res = st["results"]
    cfg = res["config"]
    ctc = res["ctc_default"]
    head = (f"**{TUNE_LABELS[name]}** (`{cfg['scenario']}`{', `--tune-gains`' if cfg['tune_gains'] else ''}; "
            f"default CTC: held-out median {ctc['L2w_median']:.2g} rad, worst {ctc['L2w_worst']:.2g} rad, "
            f"chattering {ctc['chattering_median']:.3g} N·m/s; {res['runs']} runs in {st['wall']:.0f} s on "
            f"{_results.load('tune')['data']['workers']} local worker)")
    lines = [wrap(head), "",
             "| controller | | parameters | held-out L2w median [rad] | worst [rad] | chattering median "
             "[N·m/s] | over cap | at range edge | sampler seeds: held-out median L2w | failed trial runs |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for c in cfg["controllers"]:  # the command's order (the file's keys are sorted)
        r = res["controllers"][c]
        d, t = r["default"]["test"], r["tuned"]
        lines.append(f"| `{c}` | default | — | {d['L2w_median']:.3g} | {d['L2w_worst']:.3g} | "
                     f"{d['chattering_median']:.4g} | {_pct(d['over_cap'])} | — | — | — |")
        params = ", ".join(f"{k} {v:.3g}" for k, v in t["keywords"].items())
        params += (f" ({t['feasible_trials']} of {t['trials']} trials feasible)" if t["feasible"]
                   else " (no feasible trial)")
        edge = ", ".join(f"{k} ({v})" for k, v in t["edge"].items()) or "none"
        lo, hi = r["spread"]["test_score_median"]
        tt = t["test"]
        lines.append(f"| `{c}` | tuned | {params} | {tt['L2w_median']:.3g} | {tt['L2w_worst']:.3g} | "
                     f"{tt['chattering_median']:.4g} | {_pct(tt['over_cap'])} | {edge} | {lo:.3g} – {hi:.3g} | "
                     f"{res['trial_errors'][c]} / {res['trial_runs'][c]} |")
    return "\n".join(lines) + "\n"


for _name in TUNE_STUDIES:
    BLOCKS[f"tune-{_name}"] = (lambda n: lambda: tune_table(n))(_name)


def _tuned(study: str, c: str) -> dict:
    return _tune()[study]["results"]["controllers"][c]


def _med(study: str, c: str, which: str = "tuned") -> float:
    r = _tuned(study, c)
    return (r["tuned"] if which == "tuned" else r["default"])["test"]["L2w_median"]


@block
def tune_findings() -> str:
    own, gains, nown, ngains = "default-own", "default-gains", "noisy-own", "noisy-gains"
    m = {(s, c): _med(s, c) for s in TUNE_STUDIES for c in _tune()[s]["results"]["controllers"]}
    assert m[own, "smc"] < m[own, "hybrid"] < m[own, "slotine_li"]
    assert m[gains, "hybrid"] < min(m[gains, c] for c in ("smc", "slotine_li", "ctc"))
    assert m[ngains, "hybrid"] < m[ngains, "slotine_li"] < min(m[ngains, c] for c in ("ctc", "smc"))
    ctc_n = _tune()[nown]["results"]["ctc_default"]["chattering_median"]
    smc_d = _tuned(nown, "smc")["default"]["test"]
    kp = _tuned(gains, "hybrid")["tuned"]["keywords"]["Kp"]
    fe = {c: [_tuned(s, c)["tuned"]["feasible_trials"] for s in TUNE_STUDIES
              if c in _tune()[s]["results"]["controllers"]] for c in ("smc", "slotine_li", "hybrid")}
    gain = {c: _med(own, c, "default") / m[own, c] for c in ("smc", "slotine_li", "hybrid")}
    lines = [
        f"* **Without tuning the gains, sliding mode stays ahead.** With Kp = 100, Kv = 50 fixed, tuned smc reaches "
        f"{g(m[own, 'smc'])} rad at the median held-out plant, the hybrid {g(m[own, 'hybrid'])} and Slotine–Li "
        f"{g(m[own, 'slotine_li'])}. Tuning its own terms buys the hybrid {gain['hybrid']:.1f}× over its default, "
        f"smc {gain['smc']:.1f}×, Slotine–Li {gain['slotine_li']:.1f}×.",
        f"* **With the gains tuned too, the order turns over.** The hybrid reaches {g(m[gains, 'hybrid'])} rad against "
        f"{g(m[gains, 'smc'])} for smc, {g(m[gains, 'slotine_li'])} for Slotine–Li and {g(m[gains, 'ctc'])} for CTC. "
        f"The hybrid's tuned Kp is {kp:.2g} (√Kp = {kp ** 0.5:.0f} rad/s at a 1 kHz loop).",
        f"* **With sensor noise the defaults matter more than the methods.** The default smc chatters at "
        f"{smc_d['chattering_median'] / ctc_n:.0f}× CTC's level (over the cap on {_pct(smc_d['over_cap'])} of the "
        f"noisy plants); tuned within the cap, its error rises to {g(m[nown, 'smc'])} (own terms) and "
        f"{g(m[ngains, 'smc'])} rad (gains too). With the gains tuned, the hybrid ({g(m[ngains, 'hybrid'])}) leads "
        f"Slotine–Li ({g(m[ngains, 'slotine_li'])}), CTC ({g(m[ngains, 'ctc'])}) and smc ({g(m[ngains, 'smc'])}).",
        f"* Feasible trials of 20 over the four studies: smc {_span(fe['smc'], str)}, Slotine–Li "
        f"{_span(fe['slotine_li'], str)}, the hybrid {_span(fe['hybrid'], str)}.",
    ]
    return "\n".join(wrap(x).replace("\n", "\n  ") for x in lines) + "\n\n" + source("tune") + "\n"


@block
def tune_summary() -> str:
    own, gains, ngains = "default-own", "default-gains", "noisy-gains"
    _, by = _unmodelled()
    m = {(s, c): _med(s, c) for s in TUNE_STUDIES for c in _tune()[s]["results"]["controllers"]}
    assert m[own, "smc"] < m[own, "hybrid"] and m[gains, "hybrid"] < m[gains, "smc"]
    return wrap(
        f"With the feedback gains fixed at 100/50, tuned sliding mode on CTC stays ahead (held-out median worst-joint "
        f"L2 {g(m[own, 'smc'])} rad, against {g(m[own, 'hybrid'])} for the hybrid and {g(m[own, 'slotine_li'])} for "
        f"Slotine–Li). With the gains tuned too, the hybrid leads: {g(m[gains, 'hybrid'])} rad, against "
        f"{g(m[gains, 'smc'])} for smc, {g(m[gains, 'slotine_li'])} for Slotine–Li and {g(m[gains, 'ctc'])} for CTC, "
        f"all within the cap. Under sensor noise, with the gains tuned, the hybrid ({g(m[ngains, 'hybrid'])}) leads "
        f"Slotine–Li ({g(m[ngains, 'slotine_li'])}), and sliding mode, which must widen its layer to stay within the "
        f"cap, falls {m[ngains, 'smc'] / m[ngains, 'hybrid']:.0f}× behind ({g(m[ngains, 'smc'])}). Under the Panda's "
        f"identified joint friction the hybrid loses "
        f"{by['panda', 'hybrid']['l2_unmodelled'] / by['panda', 'hybrid']['l2_rigid']:.1f}× and sliding mode "
        f"{by['panda', 'smc']['l2_unmodelled'] / by['panda', 'smc']['l2_rigid']:.0f}×.") + "\n\n" + \
        source("tune", "unmodelled") + "\n"


@block
def tune_memo() -> str:
    dc = _tune()["default-own"]["results"]["design_cache"]
    text = (f"In the default study {dc['hits']} of the {dc['hits'] + dc['misses']} design requests of the hybrid "
            f"builds reused a design (its {dc['misses']} designs took {dc['seconds']:.0f} s of solver time).")
    try:
        bt = _results.load("tune_memo")
    except FileNotFoundError:
        return wrap(text) + "\n\n" + source("tune") + "\n"
    d = bt["data"]
    text += (f" `benchmarks/bench_tune.py` timed one trial's {d['plants']} builds at {d['plain']:.2f} s without the "
             f"memo and {d['memo']:.2f} s with it ({d['plain'] / d['memo']:.1f}×, best of {d['repeat']}, one run on "
             f"a shared machine: the ratio moves from run to run).")
    return wrap(text) + "\n\n" + source("tune", "tune_memo") + "\n"


# --- examples/README.md: wall times of the studies above --------------------------------------------------------

@block
def timings() -> str:
    paper = _results.load("paper")
    camp = _results.load("campaign")
    s = paper["data"]["table1"]["settings"]
    rows = ["| what | wall | machine, date |", "|---|---|---|"]

    def where(pv):
        return f"{pv['cores']} cores, load average {pv['load_average'][0]:g}, {pv['date'][:10]}"

    rows.append(f"| `hybridctl reproduce` ({s['workers']} workers) | {s['wall_time_total']:.1f} s | "
                f"{where(paper['provenance'])} |")
    rows.append(f"| the 200-plant Panda campaign ({camp['data']['config']['workers']} workers, cold caches) | "
                f"{camp['data']['wall']:.0f} s | {where(camp['provenance'])} |")
    un = _results.load("unmodelled")
    rows.append(f"| the rigid-against-unmodelled study ({un['data']['workers']} workers) | "
                f"{un['data']['wall']:.0f} s | "
                f"{where(un['provenance'])} |")
    return "\n".join(rows) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--run", choices=sorted(STUDIES), help="run one study and write docs/results/NAME.json")
    g.add_argument("--render", action="store_true", help="rewrite every block of the documents")
    g.add_argument("--check", action="store_true", help="exit 1 if a block differs from its rendering")
    p.add_argument("--write", metavar="JSON", help="with --run: the file (default docs/results/NAME.json)")
    args = p.parse_args(argv)
    if args.run:
        STUDIES[args.run](Path(args.write or _results.RESULTS / f"{args.run}.json"))
        return 0
    stale = []
    for doc in DOCS:
        path = ROOT / doc
        text = path.read_text(encoding="utf-8")
        new = rendered(text)
        if new != text:
            stale.append(doc)
            if args.render:
                path.write_text(new, encoding="utf-8")
    verb = "rewrote" if args.render else "stale"
    print(f"{verb}: {', '.join(stale)}" if stale else "every block is up to date")
    return 1 if stale and args.check else 0


if __name__ == "__main__":
    raise SystemExit(main())
