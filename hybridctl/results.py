"""The record of a closed-loop run: every signal, its metadata, and its file format.

A :class:`SimResult` is what :func:`hybridctl.simulate` returns. It holds the
states, the reference, the tracking error e = q ⊖ q_d, ė = v − v_d, the torque
and its named parts, and enough metadata (robot, URDFs, controller description,
perturbation) to say where it came from. The metrics (L2 norm of Eq. (35),
chattering, effort) are computed from it by :mod:`hybridctl.metrics`.

It saves to a compressed ``.npz`` (arrays plus a JSON header, no pickles) and
loads back only from files with the right format tag.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from .errors import ResultFileError
from .metrics import l2_norm, summarize

FORMAT = "hybridctl-simresult-1"


@dataclasses.dataclass
class SimResult:
    """Every signal of a closed-loop run.

    Attributes (N control periods; nq, nv of the robot)
    ----------
    t: (N+1,) [s]; q, q_d: (N+1, nq); v, v_d, a_d, e, edot: (N+1, nv)
        States, reference and tracking error e = q ⊖ q_d, ė = v − v_d at t_k.
    tau: (N, nv) [N·m]
        Torque applied to the plant on [t_k, t_k+1) (after clamping).
    tau_cmd: (N, nv) [N·m]
        Torque the controller asked for (before clamping).
    tau_d: (N, nv) [N·m]
        The disturbance at t_k.
    parts: dict name -> (N, nv)
        Named parts of τ reported by the controller (τ0, u_n, u_h, u_s, u_w, …).
    signals: dict name -> (N,)
        Scalar signals reported by the controller (e.g. ``W_norm`` = ‖W‖_F).
    saturation: dict
        ``count`` (nv,) periods clamped per joint, ``max_excess`` (nv,) [N·m]
        largest |τ_cmd| − limit, ``limits`` (nv,) the limits used (inf: none).
    meta: dict
        Robot, URDFs, controller description, dt, substeps, wall time, version.
    diverged: bool
        True when the run stopped early; ``divergence`` then says when and where.
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    q_d: np.ndarray
    v_d: np.ndarray
    a_d: np.ndarray
    e: np.ndarray
    edot: np.ndarray
    tau: np.ndarray
    tau_cmd: np.ndarray
    tau_d: np.ndarray
    parts: dict = dataclasses.field(default_factory=dict)
    signals: dict = dataclasses.field(default_factory=dict)
    saturation: dict = dataclasses.field(default_factory=dict)
    meta: dict = dataclasses.field(default_factory=dict)
    diverged: bool = False
    divergence: dict | None = None

    # -- metrics --------------------------------------------------------------------------------------
    @property
    def T(self) -> float:
        """Simulated horizon [s]."""
        return float(self.t[-1] - self.t[0])

    def l2(self, t_end: float | None = None, *, degrees: bool = False) -> np.ndarray:
        """L2 norm of the tracking error per joint, Eq. (35): sqrt(1/T ∫_0^T e_i² dt), shape (nv,).

        The integral is the trapezoid rule over the control instants. ``t_end``
        evaluates it on [0, t_end] instead of the whole run; ``degrees`` reports
        it in degrees instead of radians (for revolute joints).
        """
        return l2_norm(self.t, self.e, t_end=t_end, degrees=degrees)

    def max_abs_error(self) -> np.ndarray:
        """max_t |e_i(t)| per joint, shape (nv,)."""
        return np.max(np.abs(self.e), axis=0)

    def summary(self) -> dict:
        """Headline numbers as a JSON-serialisable dict."""
        return summarize(self)

    # -- persistence -----------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write the result to a compressed ``.npz`` (every signal and the metadata as JSON)."""
        path = Path(path)
        arrays = {k: getattr(self, k) for k in ("t", "q", "v", "q_d", "v_d", "a_d", "e", "edot", "tau",
                                                  "tau_cmd", "tau_d")}
        arrays.update({f"part/{k}": v for k, v in self.parts.items()})
        arrays.update({f"signal/{k}": v for k, v in self.signals.items()})
        arrays.update({f"saturation/{k}": np.asarray(v) for k, v in self.saturation.items()})
        header = {"format": FORMAT, "meta": self.meta, "diverged": self.diverged, "divergence": self.divergence}
        arrays["header"] = np.array(json.dumps(header, default=_json_default))
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> SimResult:
        """Read a result written by :meth:`save`; ResultFileError if it is not one."""
        path = Path(path)
        if not path.is_file():
            raise ResultFileError(f"no such result file: {str(path)!r}")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except Exception as exc:
            raise ResultFileError(f"{str(path)!r} is not a hybridctl result (.npz): {exc}") from exc
        if "header" not in data:
            raise ResultFileError(f"{str(path)!r} is an .npz but not a hybridctl result (no header)")
        header = json.loads(str(data.pop("header")))
        if header.get("format") != FORMAT:
            raise ResultFileError(f"{str(path)!r} has format {header.get('format')!r}, expected {FORMAT!r}")
        groups = {"part": {}, "signal": {}, "saturation": {}}
        for key in [k for k in data if "/" in k]:
            g, name = key.split("/", 1)
            groups[g][name] = data.pop(key)
        return cls(**data, parts=groups["part"], signals=groups["signal"], saturation=groups["saturation"],
                   meta=header["meta"], diverged=header["diverged"], divergence=header["divergence"])

    def truncated(self, n_states: int) -> SimResult:
        """The first ``n_states`` samples (and n_states − 1 periods): used for partial results."""
        k = n_states - 1
        return dataclasses.replace(
            self,
            **{f: getattr(self, f)[:n_states] for f in ("t", "q", "v", "q_d", "v_d", "a_d", "e", "edot")},
            **{f: getattr(self, f)[:k] for f in ("tau", "tau_cmd", "tau_d")},
            parts={n: a[:k] for n, a in self.parts.items()},
            signals={n: a[:k] for n, a in self.signals.items()},
        )


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    return repr(o)


__all__ = ["SimResult", "FORMAT"]
