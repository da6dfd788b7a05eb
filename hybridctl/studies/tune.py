"""Tuning with an equal budget: every controller gets the same Optuna (TPE) trials on the same training plants,
and is scored, tuned and default alike, on held-out plants it never saw.

A comparison of controllers is only as fair as the effort spent on each. ``hybridctl tune --robot panda
--controllers smc,slotine_li,hybrid --trials 20 --train-plants 4 --test-plants 12 --duration 1 --out DIR``
gives each controller the same budget:

* **Search space** — each controller module declares ``SEARCH_SPACE = {keyword: (low, high, "log" |
  "linear")}`` next to its law: the sliding-mode gain K and layer Φ, Slotine–Li's adaptation gain Γ, the
  hybrid's ``model_error`` (projection bounds of (19), u_w of (23), κ of (22)) and the weight R of its H∞
  term (21), which enters (17). ``--tune-gains`` adds the feedback gains for every controller alike, from
  :data:`hybridctl.controllers.ctc.SEARCH_SPACE` (Kp and the damping ratio Kv / (2 √Kp)); CTC itself is
  then tuned too.
* **Objective** — on the K training plants (``Scenario.sample(i, seed)``, i < K), each plant's score is
  the worst joint's L2 of Eq. (35); a diverged or failed run scores :data:`PENALTY`. The objective is the
  median score over the training plants (minimised).
* **Chattering cap, a hard constraint** — a trial is feasible only when on *every* training plant the
  chattering c = mean |Δτ|/dt is at most c_max = ``cap`` × that of the default CTC on the same plant:
  its constraint value is max over the plants of c / c_max − 1 (≤ 0 feasible; a failed run counts
  :data:`FAILED_VIOLATION`), given to Optuna's TPE as the trial's constraint (``Trial.set_constraint``,
  ``constraints_func`` before Optuna 5): infeasible trials are not just penalised, the sampler models
  them apart, and the tuned point is the best *feasible* trial (the least violating one only when no
  trial is feasible, flagged ``feasible: false``). The cap is not
  part of the objective, so an optimum no longer sits on it by trading chattering for error.
* **Sampler seeds** — each controller is tuned by ``sampler_seeds`` independent TPE studies; the tuned
  parameters are the best training objective over them, and the spread of the studies' results is reported.
* **Held-out plants** — M plants with indices from :data:`TEST_OFFSET` on (disjoint from every training
  plant), on which the default and the tuned parameters of each controller, and the default CTC for the cap,
  are scored: median and worst worst-joint L2, median chattering, the fraction of plants over the cap.
  A tuned value within 5 % (of its range, in log scale for a log range) of a bound is flagged: the optimum
  may lie outside the range.
* **P per gain pair** — the hybrid's design of P by the LMI (17) depends only on its inputs; it is memoised
  by them (:func:`design_cache`), so the plants of one trial, and a repeated point, design P once.

The runs go to the campaign backends' workers (a local process pool or Ray), are appended to
``evaluations.jsonl`` once each as they finish (fsynced; a folder lock; ``--resume`` replays each TPE study
from its records, deterministic given its seed, and runs only what is missing), and end in
``results.json``, ``table.md``, ``tradeoff.png`` (held-out L2 against chattering, default against tuned)
and ``params/<controller>.json``, which loads back with ``hc.controllers.make(name, robot, params=file)``
or ``hybridctl run --params file``. Optuna is an optional extra: ``pip install "hybridctl[tune]"``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from .._io import atomic_write, read_bounded, write_json
from ..errors import CampaignError, HybridCtlError, OptionalDependencyError, ParameterError, raise_if_interrupted
from ..experiment import Experiment
from . import _pool, _store
from ._settings import check_horizon, model_flags, seed_value, workers_value

FORMAT = "hybridctl-tune-1"
#: The score of a diverged or failed run [rad] (far above any tracking error worth having).
PENALTY = 10.0
#: The constraint value of a failed run (c / c_max − 1 of a run 1000× over the cap).
FAILED_VIOLATION = 1e3
#: Held-out plant j is ``Scenario.sample(TEST_OFFSET + j, seed)``; training plant i is ``sample(i, seed)``.
TEST_OFFSET = 1_000_000
#: A tuned value this close (as a fraction of its range) to a bound is flagged.
EDGE = 0.05
OUTPUTS = ("evaluations.jsonl", "tune.json", "results.json", "table.md", "tradeoff.png")
LOCK_NAME = ".lock"


# -- search spaces ----------------------------------------------------------------------------------------
def tunable() -> tuple[str, ...]:
    """The registered controllers that declare a search space."""
    from ..controllers import REGISTRY

    return tuple(n for n, s in REGISTRY.items() if s.tunable)


def search_space(name: str, tune_gains: bool = False) -> dict:
    """The declared search space of controller ``name``: ``{parameter: (low, high, "log" | "linear")}``.

    Its own terms (the ``search_space`` of its :class:`~hybridctl.controllers.ControllerSpec`), plus the feedback
    gains (``ctc``'s space) with ``tune_gains``. ParameterError for a controller without one, or for an empty
    space.
    """
    from ..controllers import REGISTRY

    if name not in tunable():
        raise ParameterError(f"controller {name!r} declares no search space; tunable controllers are "
                             f"{list(tunable())}")
    own = REGISTRY[name].search_space
    gains = REGISTRY["ctc"].search_space
    space = {**(gains if tune_gains else {}), **({} if name == "ctc" else own)}
    if not space:
        raise ParameterError(f"controller {name!r} has no parameters of its own to tune; add --tune-gains to tune "
                             "its feedback gains")
    for key, spec in space.items():
        _check_range(name, key, spec)
    return {k: tuple(v) for k, v in space.items()}


def _check_range(name: str, key: str, spec) -> None:
    ok = isinstance(spec, (tuple, list)) and len(spec) == 3 and spec[2] in ("log", "linear")
    if ok:
        lo, hi = float(spec[0]), float(spec[1])
        ok = math.isfinite(lo) and math.isfinite(hi) and lo < hi and (spec[2] == "linear" or lo > 0)
    if not ok:
        raise ParameterError(f"{name}.SEARCH_SPACE[{key!r}] = {spec!r}: expected (low, high, 'log' | 'linear') with "
                             "low < high (and low > 0 for 'log')")


def keywords(point: dict) -> dict:
    """The factory keywords of a point of a search space: the damping ratio becomes Kv = 2 · damping · √Kp."""
    kw = {k: float(v) for k, v in point.items()}
    if "damping" in kw:
        kp = kw.get("Kp")
        if kp is None:
            raise ParameterError(f"a point with 'damping' needs 'Kp' too, got {point}")
        kw["Kv"] = 2.0 * kw.pop("damping") * math.sqrt(kp)
    return kw


def edge_flags(point: dict, space: dict, edge: float = EDGE) -> dict:
    """``{parameter: "low" | "high"}`` for each value within ``edge`` of its range's bound (log scale for log)."""
    flags = {}
    for key, (lo, hi, scale) in space.items():
        x = float(point[key])
        u = (math.log(x / lo) / math.log(hi / lo)) if scale == "log" else (x - lo) / (hi - lo)
        if u <= edge:
            flags[key] = "low"
        elif u >= 1 - edge:
            flags[key] = "high"
    return flags


# -- the design of P, memoised -----------------------------------------------------------------------------
_DESIGNS: dict = {}
DESIGN_STATS = {"hits": 0, "misses": 0, "seconds": 0.0}


def _frozen(value):
    if isinstance(value, np.ndarray) or (isinstance(value, (list, tuple)) and value and not isinstance(value[0], str)):
        a = np.asarray(value, dtype=float)
        return ("array", a.shape, a.tobytes())
    if isinstance(value, (float, np.floating)):
        return float(value)
    return value


@contextlib.contextmanager
def design_cache():
    """Within the block, :func:`hybridctl.design.design_hinf` answers a repeated set of inputs from memory.

    The design of P by (17) depends only on its keyword inputs (n, Kp, Kv, Q, R, D, E_a, E_b, γ, ξ, μ, ζ and
    the objective), so equal inputs give the equal design: the hybrid of a trial's next plant, or of a point
    met again, reuses it. :data:`DESIGN_STATS` counts hits, misses and the seconds spent designing.
    """
    from .. import design

    original = design.design_hinf
    if getattr(original, "memoised", False):
        yield
        return

    def cached(*args, **kw):
        if args:
            return original(*args, **kw)
        key = tuple(sorted((k, _frozen(v)) for k, v in kw.items()))
        hit = _DESIGNS.get(key)
        if hit is not None:
            DESIGN_STATS["hits"] += 1
            return hit
        t0 = time.perf_counter()
        out = original(**kw)
        DESIGN_STATS["seconds"] += time.perf_counter() - t0
        DESIGN_STATS["misses"] += 1
        _DESIGNS[key] = out
        return out

    cached.memoised = True
    design.design_hinf = cached
    try:
        yield
    finally:
        design.design_hinf = original


# -- one run ----------------------------------------------------------------------------------------------
def evaluate(task: dict) -> dict:
    """Run one (controller, parameters, plant) case; returns its record (never raises for a bad run).

    ``task``: ``key``, ``scenario``, ``controller``, ``point`` (a point of the search space, {} for the
    defaults), ``sample`` (:meth:`Scenario.sample`), ``duration``, ``dt``, and what the record keeps as is
    (``stage``, ``sampler_seed``, ``trial``, ``split``).
    """
    import warnings

    from .tasks import prepare

    t0 = time.perf_counter()
    rec = {k: task.get(k) for k in ("key", "stage", "controller", "sampler_seed", "trial", "split", "point")}
    run = task["run"]
    rec["plant"] = run.sample["index"]
    before = dict(DESIGN_STATS)
    try:
        _, exp = prepare(run, run.scenario, run.preset)  # the campaign's plant and experiment, built once for both
        with warnings.catch_warnings(), design_cache():
            warnings.simplefilter("ignore")
            ctrl = exp.controller(run.controller, **keywords(task["point"]))
        build = time.perf_counter() - t0
        r = exp.run(ctrl, plant=exp.make_plant(max_velocity=1e3), on_divergence="return", progress=False)
        L2 = r.l2()
        chat = float(np.mean(np.abs(np.diff(r.tau, axis=0))) / run.dt) if len(r.tau) > 1 else 0.0
        rec.update(status="diverged" if r.diverged else "ok", diverged=bool(r.diverged), L2=L2.tolist(),
                   L2w=float(np.max(L2)), chattering=chat, build_time=build)
    except HybridCtlError as exc:
        rec.update(status="error", diverged=False, error=f"{type(exc).__name__}: {exc}")
    except Exception as exc:  # noqa: BLE001 - one odd point must not end the study; it is recorded and scored
        raise_if_interrupted(exc)  # a Ctrl-C inside the compiled loop is not the point's error
        rec.update(status="error", diverged=False, error=f"internal {type(exc).__name__}: {exc} (please report)")
    rec["design"] = {k: DESIGN_STATS[k] - before[k] for k in DESIGN_STATS}
    rec["wall_time"] = time.perf_counter() - t0
    return rec


def score(rec: dict) -> float:
    """A run's score: its worst-joint L2 [rad], or :data:`PENALTY` for a failed or diverged run.

    The chattering cap is a constraint (:func:`violation`), not part of the score.
    """
    if rec.get("status") != "ok" or not math.isfinite(rec.get("L2w", math.nan)):
        return PENALTY
    return min(PENALTY, rec["L2w"])


def violation(rec: dict, cap: float, factor: float) -> float:
    """c / c_max − 1 for the cap c_max = ``factor`` × ``cap`` (≤ 0: within it); FAILED_VIOLATION for a failed run."""
    if rec.get("status") != "ok" or not math.isfinite(rec.get("chattering", math.nan)):
        return FAILED_VIOLATION
    c_max = factor * cap
    if not c_max > 0:
        return 0.0 if math.isinf(c_max) or rec["chattering"] <= 0 else FAILED_VIOLATION
    return float(rec["chattering"] / c_max - 1.0)


# -- the workers ------------------------------------------------------------------------------------------
class _Pool:
    """Runs :func:`evaluate` on tasks submitted at any time: in-process, a local process pool, or Ray tasks."""

    def __init__(self, backend: str, workers: int, address: str | None):
        self.backend, self.pending, self._started_ray = backend, {}, False
        self._queue: list = []
        self._count = 0
        if backend == "ray":
            self._ray = self._start_ray(address, workers)
            self._remote = self._ray.remote(num_cpus=1)(evaluate)
        elif workers > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor


            with _pool.deferred_sigint():
                self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                                 initializer=_pool.worker_init)
        else:
            self._pool = None

    def _start_ray(self, address, workers):

        ray, self._started_ray = _pool.start_ray(address, workers)
        return ray

    def submit(self, task: dict) -> None:
        if self.backend == "ray":
            self.pending[self._remote.remote(task)] = task["key"]
        elif self._pool is not None:
            # a spawn pool starts a worker at a submit: with SIGINT blocked, so that the worker starts with it
            # blocked (until its initializer ignores it) and a Ctrl-C while it imports is the parent's alone
            with _pool.deferred_sigint():
                self.pending[self._pool.submit(evaluate, task)] = task["key"]
        else:
            self._queue.append(task)
            self._count += 1
            self.pending[self._count] = task["key"]

    def next(self) -> dict:
        """One finished record (blocks until one is)."""
        if self.backend == "ray":
            (ref,), _ = self._ray.wait(list(self.pending), num_returns=1)
            self.pending.pop(ref)
            return self._ray.get(ref)
        if self._pool is None:
            task = self._queue.pop(0)
            self.pending.pop(next(iter(self.pending)))
            return evaluate(task)
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        done, _ = wait(list(self.pending), return_when=FIRST_COMPLETED)
        fut = next(iter(done))
        self.pending.pop(fut)
        try:
            return fut.result()
        except BrokenProcessPool as exc:
            raise CampaignError("a worker process died (killed by the system, out of memory?); the finished runs "
                                "are kept: continue with --resume") from exc

    def close(self, finished: bool) -> None:
        if self.backend == "ray":
            for ref in self.pending:
                with contextlib.suppress(Exception):
                    self._ray.cancel(ref, force=True)
            if self._started_ray:
                self._ray.shutdown()
        elif self._pool is not None:
            if finished:
                self._pool.shutdown(wait=True)
            else:

                _pool.stop_pool(self._pool, list(getattr(self._pool, "_processes", {}).values()))


# -- the studies ------------------------------------------------------------------------------------------
def _import_optuna():
    try:
        import optuna
    except ImportError:
        raise OptionalDependencyError('hybridctl tune needs Optuna, an optional extra: pip install "hybridctl[tune]"'
                                      ) from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _constraints(trial) -> tuple[float]:
    """TPE's ``constraints_func`` (Optuna < 5): the chattering-cap violation recorded on the trial (≤ 0 feasible)."""
    return (float(trial.user_attrs["violation"]),)


class _Study:
    """One TPE study of one controller and sampler seed, asked and told one trial at a time (deterministic),
    the chattering cap a hard constraint (module docstring)."""

    def __init__(self, optuna, controller: str, sampler_seed: int, base_seed: int, space: dict, trials: int):
        self.controller, self.sampler_seed, self.space, self.trials = controller, sampler_seed, space, trials
        seed = int(np.random.SeedSequence([base_seed, sampler_seed]).generate_state(1)[0])
        startup = max(1, min(10, trials // 4))
        # Optuna ≥ 5 takes a trial's constraint from Trial.set_constraint (constraints_func is deprecated there)
        self._native = hasattr(optuna.trial.Trial, "set_constraint")
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=startup,
                                             **({} if self._native else {"constraints_func": _constraints}))
        self.study = optuna.create_study(direction="minimize", sampler=sampler)
        self.dists = {k: optuna.distributions.FloatDistribution(lo, hi, log=scale == "log")
                      for k, (lo, hi, scale) in space.items()}
        self.trial = None
        self.history: list = []  # (trial number, point, value, violation)

    @property
    def finished(self) -> bool:
        return len(self.history) >= self.trials

    def ask(self) -> tuple[int, dict]:
        self.trial = self.study.ask(self.dists)
        return self.trial.number, dict(self.trial.params)

    def tell(self, value: float, violation: float) -> None:
        self.trial.set_user_attr("violation", float(violation))
        if self._native:
            self.trial.set_constraint("chattering_cap", float(violation))
        self.study.tell(self.trial, value)
        self.history.append((self.trial.number, dict(self.trial.params), float(value), float(violation)))
        self.trial = None

    def best(self) -> tuple[int, dict, float, float]:
        """(number, point, objective, violation) of the best feasible trial (violation ≤ 0); with none feasible,
        of the least violating one."""
        feasible = [h for h in self.history if h[3] <= 0]
        if feasible:
            return min(feasible, key=lambda h: (h[2], h[0]))
        return min(self.history, key=lambda h: (h[3], h[2], h[0]))


def _key(stage, controller, sampler_seed, trial, split, index) -> str:
    return f"{stage}|{controller}|{sampler_seed}|{trial}|{split}|{index}"


# -- the output folder ------------------------------------------------------------------------------------
def _inspect(out: Path, cfg: dict, resume: bool, force: bool) -> str:
    if out.exists() and not out.is_dir():
        raise CampaignError(f"--out {str(out)!r} exists and is not a folder")
    occupied = out.is_dir() and any(f.name != LOCK_NAME for f in out.iterdir())
    if not occupied:
        if resume:
            raise CampaignError(f"--resume: {str(out)!r} holds no tuning study to resume; run without --resume")
        return "new"
    if force:
        return "force"
    meta = _read_meta(out / "tune.json", resume)
    if resume:
        if not isinstance(meta, dict) or meta.get("config") != cfg:
            old = meta.get("config") if isinstance(meta, dict) else None
            raise CampaignError(f"--resume: {str(out)!r} holds a different tuning study (or none); its config is "
                                f"{old}, this one is {cfg}")
        return "resume"
    status = meta.get("status") if isinstance(meta, dict) else "not a tuning study"
    hint = " (an incomplete study: --resume continues it)" if status == "incomplete" else ""
    raise CampaignError(f"output folder {str(out)!r} exists and is not empty (status: {status}){hint}; pass --force "
                        "to overwrite")


MAX_META_BYTES = 16 * 2**20
"""The largest tune.json read (a study's is a few kB)."""


def _read_meta(path: Path, resume: bool):
    """tune.json's content, read bounded (a FIFO, a device or a huge file is not read); None when it is not JSON.
    With ``resume`` an unreadable one is a CampaignError naming it."""
    try:
        return json.loads(read_bounded(path, MAX_META_BYTES, what="a study's tune.json").decode("utf-8"))
    except (ValueError, RecursionError):  # garbage, not UTF-8, nested too deep: not a study (said by the caller)
        return None
    except OSError as exc:
        if resume or not isinstance(exc, FileNotFoundError):
            raise CampaignError(f"{'--resume: ' if resume else ''}cannot read {str(path)!r}: "
                                f"{exc.strerror or exc}") from None
        return None


def _load(path: Path, log) -> dict:
    """The records of evaluations.jsonl by key (the first of repeats); a cut last line is dropped (rewritten)."""
    return _store.repair(path, _evaluation_key, log)


_STAGES = ("default", "trial", "tuned")


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _evaluation_key(rec: dict):
    """A record's key, or None for a line that is not a well-formed record of a study (dropped, its run done
    again): every field the study reads typed, and the key the record's own stage, controller, seed, trial, split
    and plant (an edited folder is untrusted)."""
    key = rec.get("key")
    if not isinstance(key, str) or key.count("|") != 5:
        return None
    ok = (rec.get("stage") in _STAGES and isinstance(rec.get("controller"), str) and rec.get("split") in
          ("train", "test") and isinstance(rec.get("plant"), int) and not isinstance(rec.get("plant"), bool)
          and isinstance(rec.get("point"), dict) and rec.get("status") in ("ok", "diverged", "error")
          and isinstance(rec.get("diverged"), bool) and isinstance(rec.get("design", {}), dict)
          and all(_number(v) for v in rec.get("design", {}).values()))
    if ok and rec["status"] != "error":
        ok = (_number(rec.get("L2w")) and _number(rec.get("chattering")) and isinstance(rec.get("L2"), list)
              and all(_number(v) for v in rec["L2"]))
    if not ok:
        return None
    try:
        same = key == _key(rec["stage"], rec["controller"], rec.get("sampler_seed"), rec.get("trial"), rec["split"],
                           rec["plant"])
    except (TypeError, ValueError):
        return None
    return key if same else None


def resume_command(cfg: dict, out) -> str:
    """The ``hybridctl tune ... --resume`` command that continues the study ``cfg`` in ``out``."""
    return " ".join(["hybridctl tune", *model_flags(cfg["robot"], cfg.get("model")),
                     f"--scenario {shlex.quote(cfg['scenario'])}", f"--controllers {','.join(cfg['controllers'])}",
                     f"--trials {cfg['trials']}", f"--train-plants {cfg['train_plants']}",
                     f"--test-plants {cfg['test_plants']}", f"--sampler-seeds {cfg['sampler_seeds']}",
                     f"--duration {cfg['duration']!r}", f"--dt {cfg['dt']!r}", f"--seed {cfg['seed']}",
                     f"--cap {cfg['cap']!r}", *(["--tune-gains"] if cfg["tune_gains"] else []),
                     *([f"--trajectory {shlex.quote(cfg['trajectory'])}"] if cfg.get("trajectory") else []),
                     f"--out {shlex.quote(str(out))}", "--resume"])


# -- the driver -------------------------------------------------------------------------------------------
class _Run:
    """The state of one tuning study under its folder lock: records, studies, the pool."""

    def __init__(self, cfg: dict, scen, preset, records: dict, writer, pool, log):
        self.cfg, self.scen, self.records, self.writer, self.pool, self.log = cfg, scen, records, writer, pool, log
        self.preset = preset
        seed = cfg["seed"]
        self.train = [scen.sample(i, seed) for i in range(cfg["train_plants"])]
        self.test = [scen.sample(TEST_OFFSET + j, seed) for j in range(cfg["test_plants"])]
        self.waiting: dict = {}  # study -> the keys of its current trial
        self.new = 0

    def task(self, stage, controller, split, sample, point, sampler_seed=None, trial=None) -> dict:
        from .tasks import Task

        run = Task(scenario=self.scen, preset=self.preset, controller=controller, sample=sample,
                   duration=self.cfg["duration"], dt=self.cfg["dt"], trajectory=self.cfg.get("trajectory"))
        return {"key": _key(stage, controller, sampler_seed, trial, split, sample["index"]), "stage": stage,
                "controller": controller, "sampler_seed": sampler_seed, "trial": trial, "split": split,
                "point": point, "run": run}

    def need(self, tasks) -> list:
        """Submit the tasks not yet recorded; returns all their keys."""
        for t in tasks:
            if t["key"] not in self.records and t["key"] not in self.pool.pending.values():
                self.pool.submit(t)
        return [t["key"] for t in tasks]

    def record(self, rec: dict) -> None:
        self.writer.append(rec)
        self.records[rec["key"]] = rec
        self.new += 1

    def caps(self, split: str) -> dict | None:
        """Default CTC's chattering per plant index of ``split`` (None until every one is recorded)."""
        plants = self.train if split == "train" else self.test
        recs = [self.records.get(_key("default", "ctc", None, None, split, s["index"])) for s in plants]
        if any(r is None for r in recs):
            return None
        return {s["index"]: (r["chattering"] if r.get("status") == "ok" else math.inf) for s, r in zip(plants, recs)}

    def objective(self, keys) -> tuple[float, float]:
        """(median score, max violation of the cap) of one trial's training runs."""
        caps = self.caps("train")
        recs = [self.records[k] for k in keys]
        return (float(np.median([score(r) for r in recs])),
                max(violation(r, caps[r["plant"]], self.cfg["cap"]) for r in recs))

    def start_trial(self, st: _Study) -> None:
        number, point = st.ask()
        tasks = [self.task("trial", st.controller, "train", s, point, st.sampler_seed, number) for s in self.train]
        for t in tasks:  # on resume, the replayed study must ask what it asked before
            old = self.records.get(t["key"])
            if old is not None and old.get("point") != point:
                raise CampaignError(f"--resume: the replayed study of {st.controller} (sampler seed {st.sampler_seed}) "
                                    f"asks {point} at trial {number}, the records hold {old.get('point')} (another "
                                    "Optuna version?); start over with --force")
        self.waiting[st] = self.need(tasks)

    def advance(self, studies) -> None:
        """Tell every study whose trial is complete, start its next trial, and queue the held-out runs of the done."""
        progressed = True
        while progressed:
            progressed = False
            for st in studies:
                keys = self.waiting.get(st)
                if keys is None and not st.finished:
                    self.start_trial(st)
                    progressed = True
                elif keys is not None and self.caps("train") is not None and all(k in self.records for k in keys):
                    st.tell(*self.objective(keys))
                    del self.waiting[st]
                    if st.finished:
                        self.need([self.task("tuned", st.controller, "test", s, st.best()[1], st.sampler_seed)
                                   for s in self.test])
                    progressed = True

    def drive(self, studies) -> None:
        defaults = ["ctc", *[c for c in self.cfg["controllers"] if c != "ctc"]]
        self.need([self.task("default", c, split, s, {}) for c in defaults
                   for split, plants in (("train", self.train), ("test", self.test)) for s in plants])
        self.advance(studies)
        while self.pool.pending:
            self.record(self.pool.next())
            self.advance(studies)


def _validate(preset, scenario, controllers, trials, train_plants, test_plants, sampler_seeds, duration, dt, seed,
              cap, tune_gains, backend, workers, address):
    from . import scenarios as sc

    robot = preset.name
    scen = sc.get(scenario, robot, preset=preset)
    if scen.preset != robot:
        raise ParameterError(f"scenario {scen.name!r} is for preset {scen.preset!r}, not {robot!r}")
    controllers = tuple(controllers)
    if not controllers or len(set(controllers)) != len(controllers):
        raise ParameterError(f"give one or more distinct controllers, got {list(controllers)}")
    spaces = {c: search_space(c, tune_gains) for c in controllers}
    for name, n in (("trials", trials), ("train_plants", train_plants), ("test_plants", test_plants),
                    ("sampler_seeds", sampler_seeds)):
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise ParameterError(f"{name} must be an integer >= 1, got {n!r}")
    if train_plants >= TEST_OFFSET:
        raise ParameterError(f"train_plants must be below {TEST_OFFSET} (the held-out plants start there)")
    seed_value(seed)
    if not (isinstance(cap, (int, float)) and math.isfinite(cap) and cap > 0):
        raise ParameterError(f"cap (the chattering cap, relative to the default CTC's) must be > 0, got {cap!r}")
    if backend not in ("local", "ray"):
        raise ParameterError(f"backend must be 'local' or 'ray', got {backend!r}")
    if address and backend != "ray":
        raise ParameterError(f"--address {address!r} is for the Ray backend: add --backend ray")
    workers = workers_value(workers) or min(2, os.cpu_count() or 1)
    check_horizon(duration, dt, preset.nominal().nv, runs=workers if backend == "local" else 1)
    return scen, controllers, spaces, workers


def tune(out, *, robot, controllers=("smc", "slotine_li", "hybrid"), trials: int = 20, train_plants: int = 4,
         test_plants: int = 12, scenario: str = "default", seed: int = 0, sampler_seeds: int = 3,
         tune_gains: bool = False, duration: float = 1.0, dt: float = 1e-3, cap: float = 10.0,
         backend: str = "local", workers: int | None = None, address: str | None = None, force: bool = False,
         resume: bool = False, trajectory=None, log=print) -> dict:
    """Tune each controller with the same budget and score tuned and default on held-out plants (module docstring).

    Parameters
    ----------
    out:
        Output folder (``evaluations.jsonl``, ``tune.json``, ``results.json``, ``table.md``, ``tradeoff.png``,
        ``params/<controller>.json``).
    robot, scenario:
        Robot (as for :func:`hybridctl.studies.campaign.sweep`: a name, a URDF path or a Preset) and scenario
        (:mod:`hybridctl.studies.scenarios`) the plants are drawn from.
    controllers:
        Controllers to tune (:func:`tunable`); the default CTC is always run too (the chattering cap).
    trials, train_plants, test_plants, sampler_seeds:
        The budget: TPE trials per study, training plants per trial, held-out plants, studies per controller.
    tune_gains:
        Also tune the feedback gains (Kp and Kv / (2 √Kp)), for every controller alike.
    duration, dt:
        Horizon and control period of each run [s].
    cap:
        The chattering cap relative to the default CTC's on the same plant.
    backend, workers, address:
        As for :func:`hybridctl.studies.campaign.sweep`.
    trajectory:
        A motion file every run tracks instead of the preset's reference (:func:`hybridctl.trajectories.load`).
    force, resume:
        Overwrite ``out``, or continue the study recorded in it.

    Returns
    -------
    dict
        The results (as in ``results.json``).
    """
    from ..robots import Preset, model_source, resolve

    optuna = _import_optuna()
    preset = robot if isinstance(robot, Preset) else resolve(robot)  # the one look-up of the robot; passed on
    robot, model = model_source(preset)
    scen, controllers, spaces, workers = _validate(preset, scenario, controllers, trials, train_plants, test_plants,
                                                   sampler_seeds, duration, dt, seed, cap, tune_gains, backend,
                                                   workers, address)
    cfg = {"format": FORMAT, "robot": robot, "scenario": scen.name, "controllers": list(controllers),
           "trials": int(trials), "train_plants": int(train_plants), "test_plants": int(test_plants),
           "sampler_seeds": int(sampler_seeds), "tune_gains": bool(tune_gains), "duration": float(duration),
           "dt": float(dt), "seed": int(seed), "cap": float(cap),
           "spaces": {c: {k: list(v) for k, v in s.items()} for c, s in spaces.items()}}
    if model:
        cfg["model"] = model
    if trajectory is not None:
        from ..trajectories import load

        cfg["trajectory"] = str(Path(trajectory).resolve())
        load(cfg["trajectory"], preset.nominal())  # a bad file is refused before anything runs
    out = Path(out)
    _inspect(out, cfg, resume, force)

    with _store.FolderLock(out):
        mode = _inspect(out, cfg, resume, force)
        if mode == "force":
            for f in OUTPUTS:
                (out / f).unlink(missing_ok=True)
        records = _load(out / "evaluations.jsonl", log) if mode == "resume" else {}
        if mode == "resume":
            log(f"resuming: {len(records)} runs already recorded")
        studies = [_Study(optuna, c, i, seed, spaces[c], trials) for c in controllers for i in range(sampler_seeds)]
        return _execute(out, cfg, scen, preset, studies, records, backend, workers, address, log)


def _execute(out, cfg, scen, preset, studies, records, backend, workers, address, log) -> dict:

    write_json(out / "tune.json", {"config": cfg, "status": "incomplete", "pid": os.getpid()}, what="the study status")
    t0 = time.perf_counter()
    writer = _store.Records(out / "evaluations.jsonl")
    pool = run = None
    finished = False
    try:
        pool = _Pool(backend, workers, address)  # a Ctrl-C while the pool starts is an interrupted study too
        run = _Run(cfg, scen, preset, records, writer, pool, log)
        run.drive(studies)
        finished = True
    except KeyboardInterrupt:
        with contextlib.suppress(HybridCtlError):
            write_json(out / "tune.json", {"config": cfg, "status": "incomplete", "stopped": "interrupted"},
                       what="the study status")
        held = len(run.records) if run is not None else len(records)
        raise KeyboardInterrupt(f"{held} runs are recorded in {out / 'evaluations.jsonl'}; continue "
                                f"with: {resume_command(cfg, out)}") from None
    finally:
        if pool is not None:
            pool.close(finished)
        writer.close()
    wall = time.perf_counter() - t0
    results = summarize(run, studies)
    results.update(wall_time=wall, new_runs=run.new, backend=backend, workers=workers)
    _write_outputs(out, cfg, results, run)
    write_json(out / "tune.json", {"config": cfg, "status": "complete", "wall_time": wall}, what="the study status")
    log(table_md(results))
    log(f"{run.new} runs in {wall:.1f} s ({backend}, {workers} worker(s)); wrote {out}/")
    return results


# -- results ----------------------------------------------------------------------------------------------
def held_out(recs: list, caps: dict, factor: float) -> dict:
    """Statistics of one parameter set over the held-out plants (records ``recs``, CTC caps by plant)."""
    ok = [r for r in recs if r.get("status") == "ok"]
    L2w = [r["L2w"] for r in ok]
    over = [r for r in ok if r["chattering"] > factor * caps[r["plant"]]]
    return {"plants": len(recs), "ok": len(ok), "diverged": sum(bool(r.get("diverged")) for r in recs),
            "errors": sum(r.get("status") == "error" for r in recs),
            "L2w_median": float(np.median(L2w)) if L2w else None, "L2w_worst": float(np.max(L2w)) if L2w else None,
            "chattering_median": float(np.median([r["chattering"] for r in ok])) if ok else None,
            "over_cap": (len(over) + len(recs) - len(ok)) / max(len(recs), 1),
            "score_median": float(np.median([score(r) for r in recs])) if recs else None}


def _controller_results(run: _Run, c: str, studies, space: dict, caps_test: dict, caps_train: dict) -> dict:
    cfg = run.cfg
    factor = cfg["cap"]
    default_train = [run.records[_key("default", c, None, None, "train", s["index"])] for s in run.train]
    default_test = [run.records[_key("default", c, None, None, "test", s["index"])] for s in run.test]
    seeds = []
    for st in (s for s in studies if s.controller == c):
        number, point, value, viol = st.best()
        recs = [run.records[_key("tuned", c, st.sampler_seed, None, "test", s["index"])] for s in run.test]
        seeds.append({"sampler_seed": st.sampler_seed, "trials": len(st.history), "best_trial": number,
                      "point": point, "keywords": keywords(point), "train_objective": value,
                      "violation": viol, "feasible": viol <= 0,
                      "feasible_trials": sum(h[3] <= 0 for h in st.history),
                      "edge": edge_flags(point, space), "test": held_out(recs, caps_test, factor),
                      "objectives": [h[2] for h in st.history], "violations": [h[3] for h in st.history]})
    best = min(seeds, key=lambda s: (not s["feasible"], s["train_objective"], s["sampler_seed"]))
    medians = [s["test"]["score_median"] for s in seeds]
    return {"space": {k: list(v) for k, v in space.items()},
            "default": {"train_objective": float(np.median([score(r) for r in default_train])),
                        "train_violation": max(violation(r, caps_train[r["plant"]], factor) for r in default_train),
                        "test": held_out(default_test, caps_test, factor)},
            "tuned": best, "seeds": seeds,
            "spread": {"train_objective": [min(s["train_objective"] for s in seeds),
                                           max(s["train_objective"] for s in seeds)],
                       "test_score_median": [min(medians), max(medians)]}}


def summarize(run: _Run, studies) -> dict:
    """results.json: per controller its space, default and tuned (per sampler seed too), on train and held out."""
    cfg = run.cfg
    caps_test, caps_train = run.caps("test"), run.caps("train")
    ctc_test = [run.records[_key("default", "ctc", None, None, "test", s["index"])] for s in run.test]
    out = {"config": cfg, "controllers": {}, "ctc_default": held_out(ctc_test, caps_test, cfg["cap"]),
           "plants": {"train": [s["index"] for s in run.train], "test": [s["index"] for s in run.test],
                      "train_perturb_seeds": [s["perturb_seed"] for s in run.train],
                      "test_perturb_seeds": [s["perturb_seed"] for s in run.test]}}
    for c in cfg["controllers"]:
        space = {k: tuple(v) for k, v in cfg["spaces"][c].items()}
        out["controllers"][c] = _controller_results(run, c, studies, space, caps_test, caps_train)
    trial_recs = [r for r in run.records.values() if r.get("stage") == "trial"]
    design = {k: sum(r.get("design", {}).get(k, 0) for r in run.records.values()) for k in DESIGN_STATS}
    design["builds_of_hybrid"] = sum(1 for r in run.records.values() if r["controller"] == "hybrid")
    out["design_cache"] = design
    out["runs"] = len(run.records)
    out["penalty"] = PENALTY
    out["errors"] = sum(r.get("status") == "error" for r in run.records.values())
    out["trial_runs"] = {c: sum(r["controller"] == c for r in trial_recs) for c in cfg["controllers"]}
    out["trial_errors"] = {c: sum(r["controller"] == c and r.get("status") == "error" for r in trial_recs)
                           for c in cfg["controllers"]}
    return out


def _fmt(x, spec=".3g") -> str:
    return "—" if x is None else format(x, spec)


def table_md(results: dict) -> str:
    """The held-out table: per controller, default and tuned (best sampler seed), with the seeds' spread."""
    cfg = results["config"]
    gains = " and the feedback gains" if cfg["tune_gains"] else " (gains fixed at the preset's)"
    lines = [f"# Tuned against default, equal budget: {cfg['scenario']}, {cfg['duration']:g} s",
             "", f"Each controller: {cfg['sampler_seeds']} TPE studies × {cfg['trials']} trials on "
             f"{cfg['train_plants']} training plants, its own terms{gains}; scored on {cfg['test_plants']} held-out "
             f"plants. Tuned = the best training trial within {cfg['cap']:g}× the default CTC's chattering on every "
             f"training plant (a hard constraint). "
             f"L2w = worst joint's L2 [rad]; chattering = mean |Δτ|/dt [N·m/s]; over cap = fraction of "
             f"held-out plants above {cfg['cap']:g}× the default CTC's chattering (or failed); failed trial runs = "
             f"training runs that could not be built or failed (e.g. no P for (17)), scored {PENALTY:g} rad.", "",
             "| controller | parameters | train objective | held-out L2w median | L2w worst | chattering median "
             "| over cap | diverged | at range edge | seeds' held-out median score | failed trial runs |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    ctc = results["ctc_default"]
    lines.append(f"| `ctc` (reference) | default | — | {_fmt(ctc['L2w_median'])} | {_fmt(ctc['L2w_worst'])} | "
                 f"{_fmt(ctc['chattering_median'], '.4g')} | {ctc['over_cap']:.0%} | {ctc['diverged']} | — | — | — |")
    for c, r in results["controllers"].items():
        d, t = r["default"], r["tuned"]
        lines.append(f"| `{c}` | default | {_fmt(d['train_objective'])} | {_fmt(d['test']['L2w_median'])} | "
                     f"{_fmt(d['test']['L2w_worst'])} | {_fmt(d['test']['chattering_median'], '.4g')} | "
                     f"{d['test']['over_cap']:.0%} | {d['test']['diverged']} | — | — | — |")
        params = ", ".join(f"{k}={v:.3g}" for k, v in t["keywords"].items())
        params += f" ({t['feasible_trials']} of {t['trials']} trials within the cap)" if t["feasible"] else \
            " (no trial within the cap: the least over it)"
        edge = ", ".join(f"{k} ({v})" for k, v in t["edge"].items()) or "none"
        lo, hi = r["spread"]["test_score_median"]
        lines.append(f"| `{c}` | tuned: {params} | {_fmt(t['train_objective'])} | {_fmt(t['test']['L2w_median'])} | "
                     f"{_fmt(t['test']['L2w_worst'])} | {_fmt(t['test']['chattering_median'], '.4g')} | "
                     f"{t['test']['over_cap']:.0%} | {t['test']['diverged']} | {edge} | {_fmt(lo)} – {_fmt(hi)} | "
                     f"{results['trial_errors'][c]} of {results['trial_runs'][c]} |")
    dc = results.get("design_cache", {})
    if dc.get("misses") is not None:
        lines += ["", f"Design of P (17): {dc['misses']} designs ({dc['seconds']:.1f} s) for "
                  f"{dc['hits'] + dc['misses']} requests ({dc['hits']} answered from the memo)."]
    return "\n".join(lines) + "\n"


def _write_outputs(out: Path, cfg: dict, results: dict, run: _Run) -> None:
    preset = run.preset
    reference = None
    if cfg.get("trajectory"):
        from ..trajectories import load

        reference = load(cfg["trajectory"], preset.nominal())
    exp = Experiment.from_preset(preset, actual=preset.nominal(), T=cfg["dt"], dt=cfg["dt"], reference=reference)
    (out / "params").mkdir(exist_ok=True)
    for c, r in results["controllers"].items():
        base = dict(exp.controller_params.get(c, {}))
        r["params_file"] = str(out / "params" / f"{c}.json")
        write_json(out / "params" / f"{c}.json", {**base, **r["tuned"]["keywords"]}, what="the tuned parameters")
    write_json(out / "results.json", results, what="the tuning results")
    atomic_write(out / "table.md", table_md(results), what="the tuning table")
    _plot(results, run, out / "tradeoff.png")


def _plot(results: dict, run: _Run, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = results["config"]
    fig, ax = plt.subplots(figsize=(7, 5))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    test = run.test
    for i, c in enumerate(cfg["controllers"]):
        col = colours[i % len(colours)]
        seed = results["controllers"][c]["tuned"]["sampler_seed"]
        for stage, ss, face, label in (("default", None, "none", "default"), ("tuned", seed, col, "tuned")):
            recs = [run.records[_key(stage, c, ss, None, "test", s["index"])] for s in test]
            pts = np.array([(r["chattering"], r["L2w"]) for r in recs if r.get("status") == "ok"]).reshape(-1, 2)
            ax.scatter(pts[:, 0], pts[:, 1], facecolors=face, edgecolors=col, s=28, label=f"{c} {label}")
    caps = run.caps("test")
    ax.axvline(cfg["cap"] * float(np.median(list(caps.values()))), color="grey", ls="--", lw=1,
               label=f"{cfg['cap']:g}× CTC chattering (median plant)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("chattering mean |Δτ|/dt [N·m/s]")
    ax.set_ylabel("worst joint's L2 [rad]")
    ax.set_title(f"{cfg['scenario']}: held-out plants, default (hollow) vs tuned (filled)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    from ..plots import finish

    finish(fig, path, dpi=100, what="the trade-off plot")


__all__ = ["tune", "search_space", "keywords", "edge_flags", "design_cache", "evaluate", "score", "violation",
           "held_out", "summarize", "table_md", "resume_command", "PENALTY", "FAILED_VIOLATION", "TEST_OFFSET",
           "tunable", "DESIGN_STATS"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: hybridctl tune --help")
