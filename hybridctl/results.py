"""The record of a closed-loop run: every signal, its metadata, and its file format.

A :class:`SimResult` is what :func:`hybridctl.simulate` returns. It holds the
states, the reference, the tracking error e = q ⊖ q_d, ė = v − v_d, the torque
and its named parts, and enough metadata (robot, URDFs, controller description,
perturbation) to say where it came from. The metrics (L2 norm of Eq. (35),
chattering, effort) are computed from it by :mod:`hybridctl.metrics`.

It saves to a compressed ``.npz`` (arrays plus a JSON header, no pickles) and
loads back only from files with the right format tag.

:func:`robots_from_result` rebuilds, from a result's metadata alone, the two robots it
was simulated with: the actual plant of Eq. (5) and the nominal model of Eq. (7) the
controller used. A result file is data: what it records is read, never used as a place
to write to (a deleted perturbed URDF is rebuilt in the perturb cache only).
"""

from __future__ import annotations

import dataclasses
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._io import atomic_open, dumps
from .errors import HybridCtlError, ModelNotFoundError, ResultFileError
from .metrics import l2_norm, summarize
from .models import (
    BUNDLED,
    RobotModel,
    as_robot_model,
    build_from_urdf,
    check_same_joints,
    erd_robot_names,
    load_model,
    source_dirs,
)
from .perturbation import KEYWORDS as _PERTURB_KEYWORDS
from .perturbation import perturb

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
        arrays["header"] = np.array(dumps(header, default=_json_default))  # strict JSON: no NaN tokens
        with atomic_open(path, "wb", what="the result") as fh:  # a failure leaves the old file or none
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path) -> SimResult:
        """Read a result written by :meth:`save`.

        Raises
        ------
        ResultFileError
            For anything that is not a readable hybridctl result: a missing file, a file that is
            not an .npz, a damaged archive, a header that is not JSON or lacks its fields, arrays
            of the wrong kind or of inconsistent shapes.
        """
        path = Path(path)
        if not path.is_file():
            what = ("is a folder" if path.is_dir() else "is not a regular file (a device, FIFO or socket)"
                    if path.exists() else None)
            raise ResultFileError(f"{str(path)!r} {what}, not a result file" if what else
                                  f"no such result file: {str(path)!r}")
        header = _declared_and_header(path)  # every member's declared shape checked before it is decompressed
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files if k != "header"}
        except Exception as exc:
            raise ResultFileError(f"{str(path)!r} is not a hybridctl result (.npz): {_why(exc)}") from exc
        groups = {"part": {}, "signal": {}, "saturation": {}}
        for key in [k for k in data if "/" in k]:
            g, name = key.split("/", 1)
            if g not in groups:
                raise ResultFileError(f"{str(path)!r} has an unknown array {key!r}")
            groups[g][name] = data.pop(key)
        _check_arrays(data, groups, path)
        _check_time(data["t"], path)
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


_STATE_FIELDS = ("t", "q", "v", "q_d", "v_d", "a_d", "e", "edot")
_PERIOD_FIELDS = ("tau", "tau_cmd", "tau_d")


def _why(exc: BaseException) -> str:
    """One line: the exception's type and its first line."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


#: The largest JSON header read (characters); a result's is a few kB (a 7-joint arm's about 20 kB).
MAX_HEADER_CHARS = 2**22
#: The most joints a result may declare (nq, nv).
MAX_DOF = 4096


def _members(path: Path) -> dict:
    """{name: (shape, dtype)} of every member of the .npz, from its .npy header alone (nothing decompressed
    beyond the header's first bytes)."""
    import zipfile

    fmt = np.lib.format
    out = {}
    try:
        with zipfile.ZipFile(path) as zf:
            infos = zf.infolist()
            if len(infos) > 10_000:
                raise ValueError(f"{len(infos)} members")
            for info in infos:
                if not info.filename.endswith(".npy"):
                    raise ValueError(f"a member {info.filename!r} that is not an .npy array")
                with zf.open(info) as f:
                    version = fmt.read_magic(f)
                    if version == (1, 0):
                        shape, _, dtype = fmt.read_array_header_1_0(f)
                    elif version == (2, 0):
                        shape, _, dtype = fmt.read_array_header_2_0(f)
                    else:
                        raise ValueError(f"an .npy format version {version} hybridctl does not write")
                out[info.filename[:-4]] = (tuple(int(x) for x in shape), np.dtype(dtype))
    except ResultFileError:
        raise
    except Exception as exc:  # zipfile, numpy and struct raise many types on damaged bytes
        raise ResultFileError(f"{str(path)!r} is not a hybridctl result (.npz): {_why(exc)}") from None
    return out


def _declared_and_header(path: Path) -> dict:
    """The checked JSON header of ``path``, after every member's declared shape and dtype (its .npy header) are
    checked against the header's T, dt, nq and nv and the memory available: a small file declaring a huge array
    (a decompression bomb) is refused before anything is decompressed."""
    declared = _members(path)
    if "header" not in declared:
        raise ResultFileError(f"{str(path)!r} is an .npz but not a hybridctl result (no header)")
    shape, dtype = declared["header"]
    if dtype.kind != "U" or shape != () or dtype.itemsize > 4 * MAX_HEADER_CHARS:
        raise ResultFileError(f"{str(path)!r} has a damaged header (a {dtype} array of shape {shape}, expected one "
                              f"string of at most {MAX_HEADER_CHARS} characters)")
    import zipfile

    try:
        with zipfile.ZipFile(path) as zf, zf.open("header.npy") as f:
            raw = np.lib.format.read_array(f, allow_pickle=False)
    except Exception as exc:
        raise ResultFileError(f"{str(path)!r} has a damaged header ({_why(exc)})") from None
    header = _header(raw, path)
    _meta_fields(header["meta"], f" {str(path)!r}", need_time=True)
    _check_declared(declared, header["meta"], path)
    return header


def _check_declared(declared: dict, meta: dict, path: Path) -> None:
    """Declared shapes within what T/dt, nq, nv allow, numeric dtypes, and the total within the memory."""
    from ._io import MEMORY_FRACTION, available_memory

    n_max = int(round(meta["T"] / meta["dt"])) + 1  # states of a whole run (a diverged one has fewer)
    width = max(meta["nq"], meta["nv"])
    t_shape = declared.get("t", ((0,), None))[0]
    rows = t_shape[0] if len(t_shape) == 1 else -1
    if not 1 <= rows <= n_max:
        raise ResultFileError(f"{str(path)!r} declares a time vector of shape {t_shape}; its header's T = "
                              f"{meta['T']:g} s and dt = {meta['dt']:g} s allow at most {n_max} samples")
    total = 0
    for name, (shape, dtype) in declared.items():
        if name == "header":
            continue
        if dtype.kind not in "fiub" or dtype.itemsize > 16:
            raise ResultFileError(f"{str(path)!r} declares a non-numeric array {name!r} ({dtype})")
        # a signal: (rows,) or (rows, joints); a per-joint vector (saturation counts, limits): (joints,)
        if len(shape) > 2 or (len(shape) == 2 and (shape[0] > rows or shape[1] > width)) \
                or (len(shape) == 1 and shape[0] > max(rows, width)):
            raise ResultFileError(f"{str(path)!r} declares an array {name!r} of shape {shape}: more than its "
                                  f"{rows} samples of at most {width} joints allow")
        total += int(np.prod(shape, dtype=float)) * dtype.itemsize
    avail = available_memory()
    if avail is not None and total > MEMORY_FRACTION * avail:
        raise ResultFileError(f"{str(path)!r} declares {total / 2**20:.0f} MiB of arrays, more than half the memory "
                              f"available ({avail / 2**20:.0f} MiB)")


def _check_time(t: np.ndarray, path: Path) -> None:
    if not np.all(np.isfinite(t)) or (t.size > 1 and not np.all(np.diff(t) > 0)):
        raise ResultFileError(f"{str(path)!r} has a time vector that is not finite and strictly increasing")


def _is_int(x, low: int = 1, high: int = MAX_DOF) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and low <= x <= high


def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x)


def _meta_fields(meta: dict, where: str, *, need_time: bool = False) -> None:
    """The type of every meta field the rebuild (:func:`robots_from_result`) and the load read; ResultFileError."""
    bad = []
    if not _is_int(meta.get("nq")):
        bad.append(f"nq={meta.get('nq')!r} (an integer 1-{MAX_DOF})")
    if not _is_int(meta.get("nv")):
        bad.append(f"nv={meta.get('nv')!r} (an integer 1-{MAX_DOF})")
    if need_time:
        for k in ("T", "dt"):
            if not _is_num(meta.get(k)) or meta[k] <= 0:
                bad.append(f"{k}={meta.get(k)!r} (a finite number > 0)")
        if not bad and meta["T"] / meta["dt"] > 1e12:
            bad.append(f"T/dt={meta['T'] / meta['dt']:.3g} (at most 1e12 control periods)")
    for k in ("robot", "nominal_robot", "nominal_urdf", "actual_urdf"):
        if meta.get(k) is not None and not isinstance(meta[k], str):
            bad.append(f"{k}={meta[k]!r} (a string)")
    g = meta.get("gravity")
    if g is not None and not (isinstance(g, list) and len(g) == 3 and all(_is_num(x) for x in g)):
        bad.append(f"gravity={g!r} (3 finite numbers)")
    for k in ("locked_joints", "dof_names"):
        v = meta.get(k)
        if v is not None and not (isinstance(v, list) and all(isinstance(x, str) for x in v)):
            bad.append(f"{k}={v!r} (a list of joint names)")
    pert = meta.get("perturbation")
    if pert is not None and not (isinstance(pert, dict) and isinstance(pert.get("inputs", {}), dict)
                                 and (pert.get("seed") is None or _is_int(pert["seed"], 0, 2**63))
                                 and (pert.get("hash") is None or isinstance(pert["hash"], str))):
        bad.append("perturbation (a dict with inputs, an integer seed, a hash string)")
    if bad:
        raise ResultFileError(f"the result{where} has metadata of the wrong type: {'; '.join(bad)}"[:2000])


def _header(raw, path: Path) -> dict:
    """The JSON header of a result file, checked: format tag, meta dict, diverged bool, divergence."""
    try:
        if raw.dtype.kind != "U" or raw.ndim != 0:
            raise TypeError(f"a {raw.dtype} array of shape {raw.shape}, expected one string")
        header = json.loads(str(raw[()]))
    except RecursionError:
        raise ResultFileError(f"{str(path)!r} has a header nested too deeply to be a result's") from None
    except (ValueError, TypeError) as exc:
        raise ResultFileError(f"{str(path)!r} has a damaged header ({_why(exc)})") from exc
    if not isinstance(header, dict):
        raise ResultFileError(f"{str(path)!r} has a header that is not a JSON object")
    if header.get("format") != FORMAT:
        raise ResultFileError(f"{str(path)!r} has format {header.get('format')!r}, expected {FORMAT!r}")
    missing = [k for k in ("meta", "diverged", "divergence") if k not in header]
    if missing:
        raise ResultFileError(f"{str(path)!r} has a header without {missing}")
    if not isinstance(header["meta"], dict) or not isinstance(header["diverged"], bool) or \
            not (header["divergence"] is None or isinstance(header["divergence"], dict)):
        raise ResultFileError(f"{str(path)!r} has a header whose meta/diverged/divergence are of the wrong type")
    return header


def _check_arrays(data: dict, groups: dict, path: Path) -> None:
    """Every signal present, numeric, and of shapes that fit together ((N+1, ·) states, (N, ·) periods)."""
    fields = _STATE_FIELDS + _PERIOD_FIELDS
    missing = [k for k in fields if k not in data]
    extra = sorted(set(data) - set(fields))
    if missing or extra:
        raise ResultFileError(f"{str(path)!r} is missing arrays {missing}" if missing else
                              f"{str(path)!r} has unknown arrays {extra}")
    arrays = [*(data[k] for k in fields), *groups["part"].values(), *groups["signal"].values(),
              *groups["saturation"].values()]
    if any(a.dtype.kind not in "fiub" for a in arrays):
        raise ResultFileError(f"{str(path)!r} holds non-numeric arrays")
    t = data["t"]
    n1 = t.shape[0] if t.ndim == 1 else -1
    if n1 < 1:
        raise ResultFileError(f"{str(path)!r} has a time vector of shape {t.shape}, expected (N+1,)")
    bad = [k for k in _STATE_FIELDS[1:] if data[k].ndim != 2 or data[k].shape[0] != n1]
    bad += [k for k in _PERIOD_FIELDS if data[k].ndim != 2 or data[k].shape[0] != n1 - 1]
    bad += [f"part/{k}" for k, a in groups["part"].items() if a.ndim != 2 or a.shape[0] != n1 - 1]
    bad += [f"signal/{k}" for k, a in groups["signal"].items() if a.ndim != 1 or a.shape[0] != n1 - 1]
    if bad:
        raise ResultFileError(f"{str(path)!r} has arrays of inconsistent shapes: {bad} (t has {n1} samples)")


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    return repr(o)




# ------------------------------------------------------------------------------------------------
# Where a result came from: rebuilding its robots
# ------------------------------------------------------------------------------------------------
#: perturb() keywords a recorded perturbation may set again. Never ``out_dir`` (a recorded folder is not a
#: place to write to), ``name`` (the model name is the result's robot) or ``load_geometry`` (the caller's choice).
_REPERTURB_KEYWORDS = tuple(k for k in _PERTURB_KEYWORDS if k not in ("out_dir", "name", "load_geometry"))


def _known_robot(name) -> bool:
    """True for a bundled or example-robot-data robot name."""
    if not isinstance(name, str) or not name:
        return False
    if name in BUNDLED:
        return True
    try:
        return name in erd_robot_names()
    except ImportError:  # pragma: no cover - example-robot-data is a dependency
        return False


def _load(source, meta: dict) -> RobotModel:
    return load_model(source, lock_joints=tuple(meta.get("locked_joints") or ()), gravity=meta.get("gravity"))


def _nominal_of(result_meta: dict, robot, where: str) -> RobotModel:
    """The nominal robot: ``robot`` if given, else the first of the recorded sources that can be loaded."""
    meta, label = result_meta, result_meta.get("robot")
    try:
        if isinstance(robot, (RobotModel, pin.Model)):
            return as_robot_model(robot)
        if robot is not None:
            return _load(robot, meta)
        if _known_robot(meta.get("nominal_robot")):
            return _load(meta["nominal_robot"], meta)
        if meta.get("nominal_urdf") and Path(meta["nominal_urdf"]).is_file():
            return _load(meta["nominal_urdf"], meta)
        if _known_robot(label):
            return _load(label, meta)
        if meta.get("actual_urdf") and Path(meta["actual_urdf"]).is_file():
            return _load(meta["actual_urdf"], meta)
    except ModelNotFoundError as exc:
        raise ResultFileError(f"cannot rebuild the nominal robot of the result{where}: {exc}") from exc
    raise ResultFileError(
        f"cannot tell which robot the result{where} is for (robot={label!r}, nominal_robot="
        f"{meta.get('nominal_robot')!r}, nominal_urdf={meta.get('nominal_urdf')!r} does not exist); "
        "pass robot= (--robot)"
    )


def _actual_of(nominal: RobotModel, meta: dict, urdf, where: str) -> RobotModel:
    """The actual robot: ``urdf`` if given, else the recorded actual URDF, else the recorded perturbation again."""
    label = meta.get("robot")
    actual_urdf = urdf if urdf is not None else meta.get("actual_urdf")
    unperturbed = urdf is None and nominal.urdf_path is not None and _same_file(actual_urdf, meta.get("nominal_urdf"))
    if actual_urdf is None or unperturbed:
        return nominal
    if Path(actual_urdf).is_file():
        own = source_dirs(nominal.urdf_path) if nominal.urdf_path is not None else ()  # a copy's meshes: the nominal's
        pkg = tuple(dict.fromkeys([*nominal.package_dirs, *own, str(Path(actual_urdf).resolve().parent)]))
        actual = build_from_urdf(
            Path(actual_urdf),
            package_dirs=pkg,
            name=label if urdf is None and isinstance(label, str) else None,
            lock_joints=nominal.locked_joints,
            q_lock=nominal.q_lock,
            gravity=meta.get("gravity"),
            source=str(actual_urdf),
        )
        actual.q_home = np.array(nominal.q_home, dtype=float)
        return actual
    if urdf is not None:
        raise ResultFileError(f"--urdf {str(urdf)!r} does not exist")
    return _reperturb(nominal, meta, where)


def robots_from_result(result, robot=None, urdf=None) -> tuple[RobotModel, RobotModel]:
    """Rebuild the (actual, nominal) RobotModels a result was simulated with, from ``result.meta``.

    Parameters
    ----------
    result:
        A :class:`SimResult` (or a path to a saved one).
    robot:
        Override the nominal robot: a name, a URDF path or a RobotModel. Default: the
        result's ``nominal_robot`` (a robot name), else its ``nominal_urdf``, else ``robot``.
    urdf:
        Override the actual arm's URDF. Default: the result's ``actual_urdf``; if that file
        is gone (a cleared cache) but the result records its perturbation, the same
        perturbation is applied again to the nominal (same seed: the same file), written
        to the perturb cache (:func:`hybridctl.perturbation.cache_dir`) whatever the result says.

    Both get the result's locked joints and gravity (not a custom ``q_lock``: the lock
    posture is not recorded; the SRDF's is used). They are returned as loaded: a viewer
    adds stick-figure geometry itself to a model that has none.

    Returns
    -------
    (actual, nominal)
        The plant of Eq. (5) and the controller's nominal model of Eq. (7); the same object
        twice when the result was simulated on the nominal itself.

    Raises
    ------
    ResultFileError
        The result is not a hybridctl result, a robot cannot be rebuilt from it, or the
        joint count (nq, nv) of a robot differs from the result's.
    """
    source = None
    if isinstance(result, (str, os.PathLike)):
        source = str(result)
        result = SimResult.load(result)
    meta = getattr(result, "meta", None)
    where = f" {source!r}" if source else ""
    if not isinstance(meta, dict) or "nq" not in meta or "nv" not in meta or not hasattr(result, "q"):
        raise ResultFileError(f"the result{where} has no hybridctl metadata (meta['nq'], meta['nv'])")
    _meta_fields(meta, where)
    nq = int(np.asarray(result.q).shape[1]) if np.ndim(result.q) == 2 else -1
    if nq != int(meta["nq"]):
        raise ResultFileError(f"the result{where} has q of shape {np.shape(result.q)} but meta says nq={meta['nq']}")
    nominal = _nominal_of(meta, robot, where)
    _check_counts(nominal, meta, where, "robot")
    actual = _actual_of(nominal, meta, urdf, where)
    _check_counts(actual, meta, where, "urdf" if urdf is not None else "robot")
    if actual is not nominal:
        try:
            check_same_joints(nominal, actual)
        except HybridCtlError as exc:
            raise ResultFileError(f"the actual and nominal arms of the result{where} differ: {exc}") from exc
    names = meta.get("dof_names")
    if names and list(names) != nominal.dof_names:
        warnings.warn(
            f"the result{where} was simulated with joints {list(names)}, but {nominal.name!r} has "
            f"{nominal.dof_names}; drawing it anyway (same count)",
            stacklevel=2,
        )
    return actual, nominal


def _same_file(a, b) -> bool:
    try:
        return a is not None and b is not None and Path(a).resolve() == Path(b).resolve()
    except OSError:
        return False


def _check_counts(robot: RobotModel, meta: dict, where: str, option: str) -> None:
    if robot.nq != int(meta["nq"]) or robot.nv != int(meta["nv"]):
        raise ResultFileError(
            f"the result{where} is for robot {meta.get('robot')!r} with nq={meta['nq']}, nv={meta['nv']}, "
            f"but {robot.name!r} has nq={robot.nq}, nv={robot.nv}; pass the matching --{option}"
        )


def _reperturb(nominal: RobotModel, meta: dict, where: str) -> RobotModel:
    """Apply the result's recorded perturbation to the nominal again (its URDF was deleted).

    The file is data: only the perturbation's physical inputs and seed are taken from it.
    The URDF is written where :func:`~hybridctl.perturb` writes by default (its cache),
    never to a folder the result names; the recorded robot name is only the model's name
    (perturb turns it into a plain file stem).
    """
    record = meta.get("perturbation")
    if not isinstance(record, dict) or not isinstance(record.get("inputs"), dict):
        raise ResultFileError(
            f"the actual arm's URDF {meta.get('actual_urdf')!r} of the result{where} no longer exists and the "
            "result records no perturbation to rebuild it from; pass urdf= (--urdf)"
        )
    kwargs = {k: v for k, v in record["inputs"].items() if k in _REPERTURB_KEYWORDS and v is not None}
    if record.get("seed") is not None:
        kwargs["seed"] = record["seed"]
    label = meta.get("robot")
    try:
        actual = perturb(nominal, name=label if isinstance(label, str) and label else None, out_dir=None, **kwargs)
    except HybridCtlError as exc:
        raise ResultFileError(f"could not rebuild the actual arm of the result{where}: {exc}") from exc
    except (TypeError, ValueError, ArithmeticError, RuntimeError) as exc:  # values perturb's checks let through
        raise ResultFileError(f"could not rebuild the actual arm of the result{where} from its recorded "
                              f"perturbation: {_why(exc)}") from None
    if record.get("hash") and actual.perturbation.get("hash") != record["hash"]:
        warnings.warn(
            f"the rebuilt actual arm of the result{where} differs from the simulated one (perturbation hash "
            f"{actual.perturbation.get('hash')} vs {record['hash']}): the nominal URDF changed since",
            stacklevel=4,  # the caller of robots_from_result
        )
    return actual


__all__ = ["SimResult", "FORMAT", "robots_from_result"]
