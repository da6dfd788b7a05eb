r"""A Monte Carlo campaign under a robustness certificate: Theorem 1's (24) checked on every sample.

``hybridctl sweep --robot R --controllers hybrid,ctc --certificate auto|FILE`` computes the certificate
once (:func:`hybridctl.certificate.certify`, or loads the JSON of ``hybridctl certify --out``), runs the hybrid
controller of every sample with its P, structure and sgn switching (:meth:`Certificate.controller_keywords`),
starts every run on the reference (x(0) = 0, inside the error box) and records per sample, next to the
campaign's metrics, what :func:`hybridctl.certificate.check_run` finds:

``lhs``    = ∫ xᵀQx dt, the measured side of (24);
``rhs``    = ρ² ∫ ‖M0⁻¹τ_d‖² dt + x(0)ᵀPx(0), the guaranteed bound with β's computable part only
             (‖W̃(0)‖²/η ≥ 0 is unknown: W* is; lhs ≤ rhs therefore implies (24));
``ratio``  = lhs / rhs; ``holds`` = lhs ≤ rhs;
``in_box`` (the whole run in |e_j| ≤ box.e, |ė_j| ≤ box.edot), ``initial_in_box``, ``sign_switching``,
``sign_premise`` (fraction of instants with sgn(B0ᵀPx) = sgn(BᵀPx)), ``premises_held``;
``in_certified_set`` (the sample's inertial parameters lie in the certified parameter box, checked on the
actual model body by body, :func:`hybridctl.certificate.in_certified_set`), ``ideal_loop`` (no torque
saturation, measurement noise, delay nor unmodelled joint dynamics: Theorem 1 models none of them);
``covered`` = all of these: the theorem then claims lhs ≤ rhs (given Assumption 2, ``assumption2``
null: not checkable).

Plants (``sample_from``): ``"certified"`` (default) draws each sample inside the certified set (the certified
fraction × the asked spread: one mass factor and one CoM shift per Pinocchio body, a payload in 0 … m_p,
:func:`hybridctl.certificate.plant_perturbation`); ``"spread"`` draws from the whole asked spread (samples outside
the certified fraction are marked); ``"scenario"`` keeps the scenario's own plants (e.g. the paper's 2×/1.2×
two-link arm), marked the same way. The scenario's loop conditions (disturbance, noise, delay, torque limits)
always stay. The summary counts covered samples, how many of them hold and their largest lhs/rhs, and the
same among the samples not covered; ``certificate.png`` plots rhs against lhs per sample. What is guaranteed and
under which premises: docs/design.md#110-a-certified-bound-next-to-a-monte-carlo-campaign-sweep---certificate.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..certificate import (
    Box,
    Certificate,
    Spread,
    certify,
    check_run,
    check_states,
    in_certified_set,
    load_certificate,
    plant_perturbation,
)
from ..errors import InfeasibleDesign, ModelMismatchError, ParameterError
from ..experiment import preset_reference

__all__ = ["CertifiedCampaign", "prepare", "SAMPLE_FROM", "CERTIFICATE_FILE", "PLOT_FILE", "summarize",
           "table_lines", "FULL_LAW"]

SAMPLE_FROM = ("certified", "spread", "scenario")
"""Where the plants of a certified campaign come from (module docstring)."""

CERTIFICATE_FILE = "certificate.json"
PLOT_FILE = "certificate.png"
FULL_LAW = ("nn", "hinf", "vsc")
"""Theorem 1 is about the whole law (11), (15): every compensator term on."""


@dataclasses.dataclass(frozen=True, eq=False)
class CertifiedCampaign:
    """The certificate of a campaign and where its plants come from."""

    cert: Certificate
    sample_from: str = "certified"

    def config(self) -> dict:
        """What the campaign's configuration records (a resumed campaign must match it)."""
        return {"fingerprint": self.cert.fingerprint(), "sample_from": self.sample_from}

    def sample(self, scen, index: int, seed: int) -> dict:
        """Sample ``index``'s plant parameters (JSON), as :meth:`hybridctl.studies.scenarios.Scenario.sample` plus the
        spread it is drawn from (``sampling``); the scenario's noise seed is kept."""
        base = scen.sample(index, seed)
        if self.sample_from == "scenario":
            return {**base, "sampling": "scenario"}
        sp = self.cert.certified_spread if self.sample_from == "certified" else self.cert.spread
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(index), 16]))
        payload = float(sp.payload * rng.uniform()) if sp.payload > 0 else 0.0
        return {**base, "payload": payload, "mass_spread": sp.mass, "com_spread": sp.com, "mass_scale": 1.0,
                "length_scale": 1.0, "sampling": self.sample_from, "payload_frame": sp.payload_frame,
                "payload_com": list(sp.payload_com)}

    def task_data(self) -> dict:
        """What each task carries to its worker (the certificate's JSON, a few kB)."""
        return {"fingerprint": self.cert.fingerprint(), "data": self.cert.to_dict()}


def prepare(preset, controllers, certificate, *, spread=None, sample_from: str = "certified",
            duration: float, box: Box | None = None, log=print, reference=None) -> CertifiedCampaign:
    """Check the certificate options of a campaign on ``preset`` (a :class:`~hybridctl.robots.Preset`, resolved
    by the caller) and compute (``"auto"``) or load (a path) the certificate.

    Raises
    ------
    ParameterError
        No "hybrid" among ``controllers``, an unknown ``sample_from``, a certificate whose horizon is shorter
        than ``duration``, ``spread`` given with a certificate file.
        A certificate whose cover's bounds are not those of its spread, or whose sampled states are not this
        campaign's reference's (:func:`hybridctl.certificate.check_states`).
    ModelMismatchError
        A certificate for another robot, another nv or another nominal model.
    InfeasibleDesign
        A certificate without P ((17) fails even for a small fraction of the spread).
    """
    if "hybrid" not in controllers:
        raise ParameterError(f"--certificate checks (24) on the hybrid controller's runs: add hybrid to the "
                             f"controllers {list(controllers)}")
    if sample_from not in SAMPLE_FROM:
        raise ParameterError(f"sample_from must be one of {SAMPLE_FROM}, got {sample_from!r}")
    robot = preset.name
    nominal = preset.nominal()
    if isinstance(certificate, Certificate):
        cert = certificate if certificate.nominal is not None else dataclasses.replace(certificate, nominal=nominal)
    elif isinstance(certificate, (str, Path)) and str(certificate) == "auto":
        cert = _auto(preset, nominal, spread, duration, box, log, reference)
    elif isinstance(certificate, (str, Path)):
        if spread is not None:
            raise ParameterError(f"--spread {spread!r} is for --certificate auto; the certificate file "
                                 f"{str(certificate)!r} has its own spread")
        cert = _for(load_certificate(certificate, nominal), nominal)  # verified before it is believed
    else:
        raise ParameterError(f"certificate must be 'auto', a file path or a Certificate, got {certificate!r}")
    _check(cert, robot, nominal, duration)
    if not (isinstance(certificate, (str, Path)) and str(certificate) == "auto"):  # its bounds cover these runs' states
        check_states(cert, preset_reference(preset, nominal) if reference is None else reference)
    return CertifiedCampaign(cert, sample_from)


def _auto(preset, nominal, spread, duration, box, log, reference=None) -> Certificate:
    if spread is None:
        sp = Spread.from_preset(preset)
    elif isinstance(spread, Spread):
        sp = spread
    else:
        sp = Spread.parse(str(spread), payload_frame=preset.ee_frame or None)
    log(f"certifying {preset.name} for {sp.describe()} (Kp = {preset.Kp:g}, Kv = {preset.Kv:g}, "
        f"horizon {duration:g} s) ...")
    ref = preset_reference(preset, nominal) if reference is None else reference  # the runs' own reference
    return certify(nominal, sp, ref, (preset.Kp, preset.Kv), box=box or Box(),
                   horizon=float(duration), try_gains=())  # other gains: `hybridctl certify` reports them


def _for(cert: Certificate, nominal) -> Certificate:
    if cert.nv is not None and cert.nv != nominal.nv:
        raise ModelMismatchError(f"the certificate is for {cert.robot!r} with nv={cert.nv}, the campaign's robot "
                                 f"{nominal.name!r} has nv={nominal.nv}")
    return dataclasses.replace(cert, nominal=nominal)


def _check(cert: Certificate, robot: str, nominal, duration: float) -> None:
    if cert.robot != nominal.name or (cert.nv is not None and cert.nv != nominal.nv):
        raise ModelMismatchError(f"the certificate is for {cert.robot!r} (nv={cert.nv}), the campaign's robot "
                                 f"{robot!r} is {nominal.name!r} (nv={nominal.nv})")
    if cert.P is None:
        raise InfeasibleDesign(f"the certificate for {cert.robot!r} certifies nothing: (17) fails even for a "
                               f"small fraction of {cert.spread.describe()} (fraction {cert.fraction:g}); "
                               "give a smaller --spread or other gains")
    if cert.horizon is not None and duration > cert.horizon * (1 + 1e-12):
        raise ParameterError(f"the certificate covers the reference over [0, {cert.horizon:g}] s, the campaign "
                             f"runs {duration:g} s: certify for a horizon >= the duration")


# -- in the worker ----------------------------------------------------------------------------------------
_CERTS: dict = {}


def _certificate(task, nominal) -> Certificate:
    d = task.certificate
    key = (d["fingerprint"], str(nominal.urdf_path))
    if key not in _CERTS:
        if len(_CERTS) >= 4:
            _CERTS.pop(next(iter(_CERTS)))
        _CERTS[key] = Certificate.from_dict(d["data"], nominal=nominal)
    return _CERTS[key]


def perturbation(nominal, sample: dict) -> dict | None:
    """The :func:`hybridctl.perturb` keywords of a sample drawn from a spread (None: the scenario's own)."""
    if sample.get("sampling") not in ("certified", "spread"):
        return None
    sp = Spread(mass=sample["mass_spread"], com=sample["com_spread"], payload=sample["payload"],
                payload_frame=sample.get("payload_frame"), payload_com=tuple(sample.get("payload_com", (0, 0, 0))))
    return plant_perturbation(nominal, sp, sample["perturb_seed"], sample["payload"])


def apply(exp, task):
    """The experiment of a certified task: starts on the reference; the hybrid runs under the certificate."""
    cert = _certificate(task, exp.nominal)
    q0, v0, _ = exp.reference(0.0)
    params = dict(exp.controller_params)
    params["hybrid"] = {**params.get("hybrid", {}), **cert.controller_keywords(), "terms": FULL_LAW}
    return exp.replace(q0=np.asarray(q0, float).copy(), v0=np.asarray(v0, float).copy(), controller_params=params)


def check(rec: dict, result, task, actual, exp) -> dict:
    """Add the certificate's fields to a finished run's record (module docstring); returns the record."""
    cert = _certificate(task, exp.nominal)
    inside, why = in_certified_set(cert, actual, payload=task.sample["payload"])
    out: dict = {"in_certified_set": inside, "outside_reason": why or None}
    if task.controller == "hybrid":
        run = check_run(cert, result, actual=actual)
        ideal = not rec.get("saturated", False) and exp.measure is None and not exp.plant_options.get("unmodelled")
        rhs = run["rhs"]
        out.update({k: run[k] for k in ("lhs", "rhs", "holds", "in_box", "initial_in_box", "max_abs_e",
                                        "max_abs_edot", "sign_switching", "sign_premise", "premises_held",
                                        "assumption2", "x0Px0", "disturbance_energy")})
        out.update(ratio=run["lhs"] / rhs if rhs > 0 else None, ideal_loop=ideal,
                   covered=bool(run["covered"] and inside and ideal))
    rec["certificate"] = out
    return rec


# -- summary, table, plot ---------------------------------------------------------------------------------
def _group(rs: list) -> dict:
    ratios = [r["certificate"]["ratio"] for r in rs if r["certificate"].get("ratio") is not None]
    return {"runs": len(rs), "holds": sum(bool(r["certificate"]["holds"]) for r in rs),
            "max_ratio": max(ratios) if ratios else None,
            "median_ratio": float(np.median(ratios)) if ratios else None}


def summarize(records, cert: Certificate, sample_from: str) -> dict:
    """The certificate section of the campaign summary (hybrid runs that ended, one per sample)."""
    unique: dict = {}
    for r in records:
        unique.setdefault((r["sample"], r["controller"]), r)
    hyb = [r for k, r in sorted(unique.items()) if k[1] == "hybrid" and "lhs" in r.get("certificate", {})]
    cov = [r for r in hyb if r["certificate"]["covered"]]
    unc = [r for r in hyb if not r["certificate"]["covered"]]
    count = {k: sum(bool(r["certificate"][k]) for r in hyb) for k in ("in_certified_set", "initial_in_box",
                                                                      "in_box", "premises_held", "ideal_loop")}
    return {"robot": cert.robot, "rho": cert.rho, "gamma": cert.gamma, "certified": cert.certified,
            "fraction": cert.fraction, "spread": cert.spread.describe(),
            "certified_spread": cert.certified_spread.describe(), "box": dataclasses.asdict(cert.box),
            "fingerprint": cert.fingerprint(), "sample_from": sample_from, "hybrid_runs": len(hyb),
            "counts": count, "covered": _group(cov), "not_covered": _group(unc)}


def _r(x) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{x:.3g}"


def table_lines(s: dict) -> list:
    """Markdown lines of the certificate section of table.md."""
    frm = {"certified": f"drawn inside the certified set ({s['certified_spread']})",
           "spread": f"drawn from the whole asked spread ({s['spread']}); the certified set is "
                     f"{s['certified_spread']}", "scenario": "the scenario's own plants"}[s["sample_from"]]
    c, u, n = s["covered"], s["not_covered"], s["counts"]
    cert = "certified for the whole spread" if s["certified"] else f"certified fraction {s['fraction']:.3g}"
    return ["", f"## Certificate (Theorem 1, inequality (24)): ρ = {_r(s['rho'])}, {cert}", "",
            f"Plants {frm}. Runs start on the reference; the hybrid runs with the certificate's P, structure and "
            f"sgn switching. Guarantee local to |e| ≤ {s['box']['e']:g} rad, |ė| ≤ {s['box']['edot']:g} rad/s; "
            "rhs uses β's computable part x(0)ᵀPx(0) only; Assumption 2 is not checkable.", "",
            f"Of {s['hybrid_runs']} hybrid runs: {n['in_certified_set']} plants in the certified set, "
            f"{n['initial_in_box']} started in the box, {n['in_box']} stayed in the box, {n['premises_held']} met the "
            f"sign premise throughout, {n['ideal_loop']} had an ideal loop (no saturation, noise, delay, "
            "unmodelled dynamics).", "",
            "| samples | runs | lhs ≤ rhs | max lhs/rhs | median lhs/rhs |", "|---|---|---|---|---|",
            f"| covered (the theorem's claim) | {c['runs']} | {c['holds']} | {_r(c['max_ratio'])} | "
            f"{_r(c['median_ratio'])} |",
            f"| not covered (bound tested outside its premises) | {u['runs']} | {u['holds']} | {_r(u['max_ratio'])} "
            f"| {_r(u['median_ratio'])} |"]


def write_plot(records, summary: dict, path) -> Path:
    """``certificate.png`` of the campaign (:func:`hybridctl.plots.plot_certificate`)."""
    from ..plots import plot_certificate

    unique: dict = {}
    for r in records:
        unique.setdefault((r["sample"], r["controller"]), r)
    pts = [(r["certificate"]["rhs"], r["certificate"]["lhs"], bool(r["certificate"]["covered"]))
           for k, r in sorted(unique.items()) if k[1] == "hybrid" and "lhs" in r.get("certificate", {})]
    return plot_certificate(pts, path, rho=summary["rho"])
