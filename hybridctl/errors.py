"""Exceptions raised by hybridctl.

Every error the library raises on purpose derives from :class:`HybridCtlError`.
Each specific subclass also inherits the matching built-in exception, so
``except ValueError`` keeps working for callers that do not know hybridctl.
Messages name the offending value and what was expected, and a way on in the caller's terms: a keyword to
pass when called from Python, a command-line flag inside :func:`command_line_terms` (``hybridctl``'s main),
through :func:`in_callers_terms`.
"""

from __future__ import annotations

import contextlib
import contextvars

_TERMS = contextvars.ContextVar("hybridctl_terms", default="python")


@contextlib.contextmanager
def command_line_terms():
    """Within it, :func:`in_callers_terms` gives the command line's spelling (the ``hybridctl`` CLI's main)."""
    token = _TERMS.set("command line")
    try:
        yield
    finally:
        _TERMS.reset(token)


def in_callers_terms(python: str, command_line: str) -> str:
    """The way on a message names, as its caller spells it: ``python`` (e.g. ``"lock_joints=['j2']"``), or
    ``command_line`` (e.g. ``"--lock j2"``) within :func:`command_line_terms`."""
    return command_line if _TERMS.get() == "command line" else python


class HybridCtlError(Exception):
    """Root of every exception raised by hybridctl."""


class ModelNotFoundError(HybridCtlError, FileNotFoundError):
    """A URDF path does not exist, or a robot name is unknown."""


class URDFError(HybridCtlError, ValueError):
    """A URDF file could not be parsed or does not describe a usable robot."""


class SingularMassMatrixError(URDFError):
    """The joint-space inertia M(q) is singular: some moving joint carries no mass (massless links)."""


class UnsupportedJointError(URDFError):
    """A joint hybridctl cannot drive as given (floating base, planar or mimic joint, zero axis)."""


class ModelMismatchError(HybridCtlError, ValueError):
    """Two models (nominal and actual) do not have the same joints."""


class UnknownKeywordError(HybridCtlError, TypeError):
    """A keyword argument that the function does not know (a typo would otherwise be ignored)."""


class ShapeError(HybridCtlError, ValueError):
    """An array argument has the wrong shape."""


class ParameterError(HybridCtlError, ValueError):
    """A scalar or matrix parameter is outside its valid range."""


class InertiaError(URDFError, ParameterError):
    """A moving link's mass or inertia is not a physical rigid body (NaN or negative mass, non-PSD inertia).

    Both a :class:`URDFError` (the file is wrong) and a :class:`ParameterError` (a physical
    parameter is out of range), as :func:`hybridctl.perturb` raised for such links before.
    """


class FrameNotFoundError(HybridCtlError, KeyError):
    """A frame name does not exist in the model."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class TrajectoryError(HybridCtlError, ValueError):
    """A reference trajectory is invalid (wrong shape, or leaves joint limits)."""


class InfeasibleDesign(HybridCtlError, ValueError):
    """The matrix inequality (17) has no solution for the given parameters."""


class SolverError(HybridCtlError, RuntimeError):
    """The convex solver failed for a reason other than infeasibility."""


class DivergenceError(HybridCtlError, RuntimeError):
    """A simulation produced a non-finite or exploding state.

    Attributes
    ----------
    time:
        Simulated time at which the divergence was detected [s].
    joint:
        Name of the first joint whose state diverged.
    result:
        The partial :class:`~hybridctl.results.SimResult` up to that time,
        so nothing computed before the divergence is lost.
    """

    def __init__(self, message: str, *, time: float, joint: str, result=None):
        super().__init__(message)
        self.time = time
        self.joint = joint
        self.result = result


class SourceError(HybridCtlError, RuntimeError):
    """A part of the closed loop (reference, controller, disturbance) returned a bad value during a run.

    Raised by :func:`~hybridctl.simulate` at the period it happened, naming the source, so that a NaN
    torque is not reported as the plant diverging. ``source`` is ``"reference"``, ``"controller"`` or
    ``"disturbance"``; ``time`` [s] is the control instant; ``result`` is the partial run up to it.
    """

    def __init__(self, message: str, *, source: str, time: float, result=None):
        super().__init__(message)
        self.source = source
        self.time = time
        self.result = result


class CampaignError(HybridCtlError, RuntimeError):
    """A campaign cannot start or continue (existing output, another writer, unreachable cluster, full disk)."""


class ReproduceError(HybridCtlError, ValueError):
    """Bad arguments to reproduce (unknown case, horizon, output folder)."""


class OptionalDependencyError(HybridCtlError, ImportError):
    """An optional extra (e.g. ``viz``) is needed but not installed."""


class ResultFileError(HybridCtlError, ValueError):
    """A file is not a hybridctl result, or does not match the given robot."""


class OutputFileError(HybridCtlError, OSError):
    """A file hybridctl writes (e.g. a perturbed URDF) could not be written; the message names the path.

    ``filename`` is the path, ``errno`` the system's error number (None when unknown).
    """

    def __str__(self) -> str:  # the one-line message, not OSError's "[Errno n] strerror: filename"
        return str(self.args[0]) if len(self.args) == 1 else super().__str__()


class PortInUseError(HybridCtlError, OSError):
    """A TCP port asked for (e.g. the meshcat viewer's ``--port``) is already taken."""


class VizError(HybridCtlError, RuntimeError):
    """The meshcat server could not be started, exited, or stopped answering."""


class ModelWarning(UserWarning):
    """A robot model loads, but something in it was read in a way the user should know about."""


class LiveError(HybridCtlError, RuntimeError):
    """A live control loop stopped on a fault: the robot went silent, a packet was foreign, the safety layer
    tripped, the loop missed its deadlines. ``reason`` names it; ``result`` is the record up to the stop (the
    data is kept)."""

    def __init__(self, message: str, *, reason: str, result=None, timing=None):
        super().__init__(message)
        self.reason = reason
        self.result = result
        self.timing = timing


def interrupt_of(exc: BaseException) -> KeyboardInterrupt | None:
    """The KeyboardInterrupt ``exc`` came of, or None: a SIGINT that lands inside a compiled (numba) call comes out
    as ``SystemError: ... returned a result with an exception set``, the KeyboardInterrupt its ``__cause__``."""
    for _ in range(32):
        if exc is None or isinstance(exc, KeyboardInterrupt):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def raise_if_interrupted(exc: BaseException) -> None:
    """Raise KeyboardInterrupt if ``exc`` came of one (:func:`interrupt_of`). A handler that records a run's error
    calls this first, so that a Ctrl-C is never taken for a failed run."""
    ki = interrupt_of(exc)
    if ki is not None:
        raise KeyboardInterrupt(*ki.args) from None


__all__ = [
    "interrupt_of",
    "raise_if_interrupted",
    "HybridCtlError",
    "ModelNotFoundError",
    "URDFError",
    "InertiaError",
    "SingularMassMatrixError",
    "UnsupportedJointError",
    "ModelMismatchError",
    "UnknownKeywordError",
    "ShapeError",
    "ParameterError",
    "FrameNotFoundError",
    "TrajectoryError",
    "InfeasibleDesign",
    "SolverError",
    "DivergenceError",
    "SourceError",
    "CampaignError",
    "ReproduceError",
    "OptionalDependencyError",
    "ResultFileError",
    "OutputFileError",
    "PortInUseError",
    "VizError",
    "LiveError",
    "ModelWarning",
]
