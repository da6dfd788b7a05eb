"""Monte Carlo robustness campaigns: every controller on the same sampled plants, streamed to disk.

``hybridctl sweep --robot panda --controllers pd,ctc,smc,slotine_li,hybrid --samples 200 --duration 5
--seed 7 --out results/sweep`` samples ``samples`` plants from the scenario (seeded: sample i of seed s
is the same plant on any backend), runs every controller on each, and writes into ``--out``:

``campaign.json``  the configuration and ``status`` ("incomplete" until the last record is written)
``samples.jsonl``  one line per (sample, controller): the sampled parameters and the outcome, enough to
                   re-run that case alone (:func:`rerun`)
``summary.json``   per controller: median, p95 and worst L2 per joint, max |e|, RMS torque, chattering,
                   fractions diverged / saturated
``table.md``       the same as a table; ``boxplots.png`` L2 per controller

Backends: ``local`` (a process pool over the local cores, the default) and ``ray`` (Ray tasks, on an
existing cluster with ``address`` or a local Ray instance). Records hold metrics only, never full
trajectories, and go to disk as they arrive, so memory stays flat in the number of samples.
"""

from __future__ import annotations

import json
import math
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

from . import plants
from .errors import HybridCtlError, OptionalDependencyError, ParameterError

FORMAT = "hybridctl-campaign-1"


class CampaignError(HybridCtlError, RuntimeError):
    """A campaign cannot start or continue (existing output, unreachable cluster, full disk)."""


def run_one(task: dict) -> dict:
    """Run one (sample, controller) case; returns its JSON record (never raises for a bad run)."""
    import warnings

    from . import scenarios as sc
    from .presets import presets

    t0 = time.perf_counter()
    scen = sc.get(task["scenario"])
    p = presets[scen.preset]
    s = task["sample"]
    rec = {"sample": s["index"], "controller": task["controller"], "scenario": scen.name, "params": s}
    try:
        nominal = p.nominal()
        kw = {"mass_spread": s["mass_spread"], "com_spread": s["com_spread"], "seed": s["perturb_seed"]}
        if s["payload"] > 0:
            kw.update(payload=s["payload"], payload_frame=p.ee_frame)
        if s["mass_scale"] != 1.0:
            kw["mass_scale"] = s["mass_scale"]
        if s["length_scale"] != 1.0:
            kw["length_scale"] = s["length_scale"]
        if s["mass_spread"] == 0 and s["com_spread"] == 0:
            kw.pop("seed")
        from .perturb import perturb

        actual = perturb(nominal, load_geometry=False, **kw)
        exp = _experiment(p, scen, actual, s, task)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ctrl = exp.controller(task["controller"], seed=task.get("net_seed", 0))
        r = exp.run(ctrl, on_divergence="return", progress=False, max_velocity=task.get("max_velocity", 1e3),
                    meta={"sample": s["index"]})
        dt = task["dt"]
        sat = r.saturation["count"]
        rec.update({
            "status": "diverged" if r.diverged else "ok",
            "diverged": bool(r.diverged),
            "divergence_time": r.divergence["time"] if r.diverged else None,
            "divergence_joint": r.divergence["joint"] if r.diverged else None,
            "L2": r.l2().tolist(),
            "max_abs_error": float(np.max(np.abs(r.e))),
            "rms_torque": float(np.sqrt(np.mean(r.tau**2))) if len(r.tau) else 0.0,
            "chattering": float(np.mean(np.abs(np.diff(r.tau, axis=0))) / dt) if len(r.tau) > 1 else 0.0,
            "saturated_fraction": float(np.mean(np.any(np.abs(r.tau_cmd) > r.saturation["limits"], axis=1)))
            if len(r.tau) else 0.0,
            "saturated": bool(sat.sum() > 0),
            "actual_urdf": str(actual.urdf_path),
        })
    except HybridCtlError as exc:
        rec.update({"status": "error", "error": f"{type(exc).__name__}: {exc}", "diverged": False})
    rec["wall_time"] = time.perf_counter() - t0
    return rec


def _experiment(preset, scen, actual, sample: dict, task: dict):
    """The preset's experiment on this sample's plant, with the scenario's disturbance scale and sensors."""
    from .plants import MeasurementModel

    exp = preset.experiment(actual=actual, T=task["duration"], dt=task["dt"], torque_limits=scen.torque_limits,
                            plant=task.get("plant") or scen.plant, unmodelled=scen.unmodelled,
                            substeps=scen.substeps)
    changes = {}
    if scen.disturbance_scale != 1.0:
        changes["disturbance"] = lambda t, d=exp.disturbance, k=scen.disturbance_scale: k * d(t)
    if scen.noise_q or scen.noise_v or scen.delay:
        changes["measure"] = MeasurementModel(actual.model, scen.noise_q, scen.noise_v, scen.delay,
                                              sample["noise_seed"])
    return exp.replace(**changes) if changes else exp


def rerun(record: dict, *, duration: float, dt: float = 1e-3):
    """Re-run one line of samples.jsonl alone; returns its record (the same numbers, wall time aside)."""
    return run_one({"scenario": record["scenario"], "controller": record["controller"], "sample": record["params"],
                    "duration": duration, "dt": dt})


# -- backends ---------------------------------------------------------------------------------------------
def _local(tasks, workers: int):
    if workers <= 1:
        for t in tasks:
            yield run_one(t)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(run_one, t) for t in tasks]
        for f in as_completed(futures):
            yield f.result()


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """Fail fast (bounded time) when a Ray address cannot be reached."""
    if address in ("auto", "local"):
        return
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    try:
        port_n = int(port)
    except ValueError:
        raise CampaignError(f"Ray address {address!r} is not host:port (or ray://host:port)") from None
    try:
        with socket.create_connection((host or "127.0.0.1", port_n), timeout=timeout):
            pass
    except OSError as exc:
        raise CampaignError(f"cannot reach the Ray cluster at {address!r} within {timeout:g} s: {exc}") from None


def _ray(tasks, address: str | None, workers: int):
    try:
        import ray
    except ImportError:
        raise OptionalDependencyError('the Ray backend needs Ray: pip install "hybridctl[cluster]"') from None
    started = False
    if not ray.is_initialized():
        if address:
            _check_reachable(address)
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
            started = True
    try:
        remote = ray.remote(num_cpus=1)(run_one)
        pending = [remote.remote(t) for t in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()


# -- campaign ---------------------------------------------------------------------------------------------
def _config(robot, scenario, controllers, samples, duration, seed, dt) -> dict:
    return {"format": FORMAT, "robot": robot, "scenario": scenario, "controllers": list(controllers),
            "samples": int(samples), "duration": float(duration), "seed": int(seed), "dt": float(dt)}


def sweep(out, *, robot: str, controllers=("ctc", "hybrid"), samples: int = 20, duration: float = 5.0,
          seed: int = 0, scenario: str = "default", backend: str = "local", workers: int | None = None,
          address: str | None = None, dt: float = 1e-3, force: bool = False, resume: bool = False,
          progress: bool | None = None, plant: str | None = None, log=print) -> dict:
    """Run a campaign (module docstring); returns the summary dict.

    ``plant`` overrides the scenario's simulator (a key of :data:`hybridctl.plants.REGISTRY`).
    """
    from . import scenarios as sc
    from .controllers import NAMES
    from .presets import presets

    presets[robot]  # unknown preset: lists the valid ones
    scen = sc.get(scenario, robot)
    if scen.preset != robot:
        raise ParameterError(f"scenario {scen.name!r} is for preset {scen.preset!r}, not {robot!r}")
    controllers = tuple(controllers)
    bad = [c for c in controllers if c not in NAMES]
    if bad:
        raise ParameterError(f"unknown controllers {bad}; valid controllers are {list(NAMES)}")
    if not controllers:
        raise ParameterError("give at least one controller")
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise ParameterError(f"samples must be an integer >= 1, got {samples!r}")
    if not (duration > 0):
        raise ParameterError(f"duration must be > 0, got {duration!r}")
    if backend not in ("local", "ray"):
        raise ParameterError(f"backend must be 'local' or 'ray', got {backend!r}")
    workers = workers or min(2, os.cpu_count() or 1)
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise OptionalDependencyError('the Ray backend needs Ray: pip install "hybridctl[cluster]"') from None
        if address:
            _check_reachable(address)  # before anything is written
    if plant is not None and plant not in plants.REGISTRY:
        raise ParameterError(f"unknown plant {plant!r}; valid plants are {sorted(plants.REGISTRY)}")
    plant = plant or scen.plant
    cfg = _config(robot, scen.name, controllers, samples, duration, seed, dt)
    if plant != "pinocchio":
        cfg["plant"] = plant
    out = Path(out)
    jsonl, meta = out / "samples.jsonl", out / "campaign.json"
    done: set = set()
    if out.exists() and any(out.iterdir()):
        old = json.loads(meta.read_text()) if meta.is_file() else None
        if resume:
            if old is None or old.get("config") != cfg:
                raise CampaignError(f"--resume: {out} holds a different campaign (or none); its config is "
                                    f"{old and old.get('config')}")
            done = {(r["sample"], r["controller"]) for r in _read(jsonl)}
            log(f"resuming: {len(done)} of {samples * len(controllers)} runs already done")
        elif force:
            for f in ("samples.jsonl", "campaign.json", "summary.json", "table.md", "boxplots.png"):
                (out / f).unlink(missing_ok=True)
        else:
            status = old.get("status") if old else "not a campaign"
            hint = " (an incomplete campaign: --resume continues it)" if status == "incomplete" else ""
            raise CampaignError(f"output folder {str(out)!r} exists and is not empty (status: {status}){hint}; "
                                "pass --force to overwrite")
    out.mkdir(parents=True, exist_ok=True)
    _write_json(meta, {"config": cfg, "status": "incomplete", "started": time.time()})
    tasks = [{"scenario": scen.name, "controller": c, "sample": scen.sample(i, seed), "duration": duration, "dt": dt,
              "plant": plant} for i in range(samples) for c in controllers if (i, c) not in done]
    bar = _bar(len(tasks), progress)
    t0 = time.perf_counter()
    gen = _local(tasks, workers) if backend == "local" else _ray(tasks, address, workers)
    try:
        with open(jsonl, "a", encoding="utf-8") as fh:
            for rec in gen:
                fh.write(json.dumps(rec) + "\n")
                fh.flush()
                if bar is not None:
                    bar.update(1)
    except OSError as exc:
        raise CampaignError(f"writing {jsonl} failed ({exc}); the campaign is marked incomplete: free space, "
                            "then run again with --resume") from exc
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    summary = summarize(list(_read(jsonl)), controllers, samples)
    _write_json(out / "summary.json", summary)
    (out / "table.md").write_text(table_md(summary, cfg))
    _boxplots(list(_read(jsonl)), controllers, out / "boxplots.png")
    _write_json(meta, {"config": cfg, "status": "complete", "wall_time": wall, "backend": backend,
                       "workers": workers, "samples_per_second": samples / wall if wall > 0 else None})
    log(table_md(summary, cfg))
    log(f"{len(tasks)} runs in {wall:.1f} s ({backend}, {workers} worker(s)); wrote {out}/")
    return summary


def _bar(total, progress):
    if progress is False or (progress is None and not sys.stderr.isatty()):
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", file=sys.stderr)


def _write_json(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    tmp.replace(path)


def _read(path: Path):
    if not path.is_file():
        return
    with open(path, encoding="utf-8") as fh:
        for line in fh:
            line = line.strip()
            if line:
                try:
                    yield json.loads(line)
                except json.JSONDecodeError:  # a line cut by a crash: that run is redone on resume
                    continue


def summarize(records, controllers, samples: int) -> dict:
    """Per-controller statistics from the records, independent of their order (sorted first)."""
    records = sorted(records, key=lambda r: (r["sample"], r["controller"]))
    out = {}
    for c in controllers:
        rs = [r for r in records if r["controller"] == c]
        ok = [r for r in rs if r.get("status") == "ok"]
        stats = {"runs": len(rs), "diverged_fraction": sum(r.get("diverged", False) for r in rs) / max(len(rs), 1),
                 "error_fraction": sum(r.get("status") == "error" for r in rs) / max(len(rs), 1),
                 "saturated_fraction": sum(r.get("saturated", False) for r in ok) / max(len(ok), 1)}
        if ok:
            L2 = np.array([r["L2"] for r in ok])
            stats.update({
                "L2_median": np.median(L2, 0).tolist(), "L2_p95": np.percentile(L2, 95, axis=0).tolist(),
                "L2_worst": L2.max(0).tolist(),
                "max_abs_error_median": float(np.median([r["max_abs_error"] for r in ok])),
                "max_abs_error_worst": float(max(r["max_abs_error"] for r in ok)),
                "rms_torque_median": float(np.median([r["rms_torque"] for r in ok])),
                "chattering_median": float(np.median([r["chattering"] for r in ok])),
            })
        out[c] = stats
    return {"controllers": out, "samples": samples, "complete": all(v["runs"] == samples for v in out.values())}


def table_md(summary: dict, cfg: dict) -> str:
    """The campaign table: per controller, L2 per joint (median / p95 / worst), errors, effort, failures."""
    def fmt(v):
        return ", ".join(f"{x:.3g}" for x in v)

    lines = [f"# Campaign: {cfg['scenario']} — {cfg['samples']} samples, {cfg['duration']:g} s, seed {cfg['seed']}", "",
             "L2 [rad] per joint; max abs e [rad] over all joints; RMS τ [N·m] and chattering = mean |Δτ|/dt "
             "[N·m/s], medians over the samples.", "",
             "| controller | L2 median | L2 p95 | L2 worst | max abs e (median / worst) | RMS τ | chattering "
             "| diverged | saturated |", "|---|---|---|---|---|---|---|---|---|"]
    for c, s in summary["controllers"].items():
        if "L2_median" not in s:
            lines.append(f"| `{c}` | — | — | — | — | — | — | {s['diverged_fraction']:.0%} | — |")
            continue
        lines.append(f"| `{c}` | {fmt(s['L2_median'])} | {fmt(s['L2_p95'])} | {fmt(s['L2_worst'])} | "
                     f"{s['max_abs_error_median']:.3g} / {s['max_abs_error_worst']:.3g} | "
                     f"{s['rms_torque_median']:.4g} | "
                     f"{s['chattering_median']:.4g} | {s['diverged_fraction']:.0%} | {s['saturated_fraction']:.0%} |")
    return "\n".join(lines) + "\n"


def _boxplots(records, controllers, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [[max(r["L2"]) for r in records if r["controller"] == c and r.get("status") == "ok"] for c in controllers]
    fig, ax = plt.subplots(figsize=(max(5, 1.3 * len(controllers)), 4))
    ax.boxplot([d if d else [math.nan] for d in data], tick_labels=list(controllers))
    ax.set_yscale("log")
    ax.set_ylabel("L2 of the worst joint [rad]")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


__all__ = ["sweep", "run_one", "rerun", "summarize", "CampaignError"]
