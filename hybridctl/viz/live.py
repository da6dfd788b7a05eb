"""Live mode: a running :func:`~hybridctl.simulate` shown in (scaled) real time.

Every shown control period places the plant of Eq. (5) at the simulated q(t_k) and the nominal
ghost of Eq. (7) at the desired q_d(t_k), sleeping so that simulated time runs at ``speed`` × wall
time. :class:`LiveViz` is the object ``simulate(viz=...)`` takes: its :meth:`LiveViz.attach` gives
simulate the callback and its period, its :meth:`LiveViz.finish` keeps the run as an animation.
"""

from __future__ import annotations

import math
import time
import warnings

import numpy as np
import pinocchio as pin

from .._validate import count, positive
from ..errors import ModelMismatchError, ParameterError
from ..models import as_robot_model
from .viewer import Viewer


class LiveViz:
    """Show a running :func:`~hybridctl.simulate` in (scaled) real time.

    Pass it as ``simulate(..., viz=live)`` (simulate calls :meth:`attach` before the run and
    :meth:`finish` after it), or use ``simulate(..., **live.simulate_kwargs(dt))`` and call
    :meth:`finish` yourself. Every call places the actual arm at q and the ghost at q_d,
    sleeps so that simulated time runs at ``speed`` × wall time (a simulation slower than that
    is shown as fast as it runs), and redraws the end-effector paths a few times per second.
    :meth:`finish` then loads the whole run as an animation.

    Parameters
    ----------
    viewer:
        A :class:`~hybridctl.viz.Viewer`; a robot to build one from (``Viewer(viewer, **viewer_kw)``);
        or None: :meth:`attach` builds ``Viewer(robot, nominal, **viewer_kw)`` for the simulated
        plant, with the controller's nominal model as the ghost.
    speed:
        Simulated seconds per wall second (1 = real time; < 1 slow motion).
    fps:
        Poses sent per wall second at most.
    paths:
        Draw the end-effector paths while running.
    reference, T:
        Optional reference ``ref(t) -> (q_d, v_d, a_d)`` and horizon [s]: the camera is fitted to
        the desired motion before the run starts.
    **viewer_kw:
        Keywords of the :class:`~hybridctl.viz.Viewer` this builds (``port``, ``open``, ``server``, …).

    Raises
    ------
    ParameterError
        ``speed``, ``fps`` or ``T`` is not a finite number > 0.
    """

    def __init__(self, viewer=None, *, speed: float = 1.0, fps: float = 30, paths: bool = True, reference=None,
                 T: float | None = None, **viewer_kw):
        self.speed = positive(speed, "speed")
        self.fps = positive(fps, "fps")
        self.paths = paths
        self._reference = reference
        self._T = None if T is None else positive(T, "T")
        self._viewer_kw = viewer_kw
        if viewer is None or isinstance(viewer, Viewer):
            self.viewer = viewer
        else:
            self.viewer = Viewer(viewer, **viewer_kw)
        self._restart()
        if self.viewer is not None:
            self._fit_reference()

    def _restart(self) -> None:
        self._wall0 = None
        self._t0 = 0.0
        self._last_path = 0.0
        self._p: list[np.ndarray] = []
        self._p_d: list[np.ndarray] = []

    def _fit_reference(self) -> None:
        if self._reference is not None and self._T is not None:
            ts = np.linspace(0.0, self._T, 60)
            self.viewer.fit_camera(np.array([np.asarray(self._reference(t)[0], dtype=float) for t in ts]))

    def simulate_kwargs(self, dt: float) -> dict:
        """``{"callback": self, "callback_every": k}`` with k control periods of ``dt`` [s] per shown frame."""
        dt = positive(dt, "dt")
        return {"callback": self, "callback_every": max(1, int(round(self.speed / (self.fps * dt))))}

    def attach(self, robot, nominal, dt: float, callback=None, callback_every: int = 10):
        """Get ready to show a run; what :func:`~hybridctl.simulate` calls with ``viz=self``.

        Parameters
        ----------
        robot:
            The simulated plant (RobotModel or pinocchio.Model). Without a viewer yet, this
            builds ``Viewer(robot, nominal, **viewer_kw)``; with one, its joint counts must match.
        nominal:
            The controller's nominal RobotModel, drawn as the ghost of a viewer built here
            (None: the plant itself).
        dt:
            Control period [s].
        callback, callback_every:
            simulate's own ``callback(t, q, v, q_d)`` and its period [control periods], if any:
            it keeps its rate. simulate then calls every gcd of both periods, and each of the
            two is called exactly when its own period divides the step index.

        Returns
        -------
        (callback, callback_every)
            What simulate must call, and every how many control periods.

        Raises
        ------
        ParameterError
            ``dt`` is not > 0, or ``callback_every`` is not an integer >= 1.
        ModelMismatchError
            The existing viewer's robot has other joint counts than ``robot``.
        """
        dt = positive(dt, "dt")
        if callback is not None:
            callback_every = count(callback_every, "callback_every")
        if self.viewer is None:
            self.viewer = Viewer(robot, nominal, **self._viewer_kw)
            self._fit_reference()
        elif robot is not None:
            plant, shown = as_robot_model(robot), self.viewer.actual
            if (plant.nq, plant.nv) != (shown.nq, shown.nv):
                raise ModelMismatchError(
                    f"the viewer shows {shown.name!r} with nq={shown.nq}, nv={shown.nv}, but the simulated plant "
                    f"{plant.name!r} has nq={plant.nq}, nv={plant.nv}"
                )
        self._restart()
        every = self.simulate_kwargs(dt)["callback_every"]
        if callback is None:
            return self, every
        return _both(self, every, callback, callback_every)

    def __call__(self, t, q, v, q_d) -> None:
        now = time.perf_counter()
        if self._wall0 is None:
            self._wall0, self._t0, self._last_path = now, float(t), now
        delay = self._wall0 + (float(t) - self._t0) / self.speed - now
        if delay > 0:
            time.sleep(delay)
        viewer = self.viewer
        viewer.display(q, q_d)
        if self.paths:
            a, n = viewer.actual.model, viewer.nominal.model
            self._p.append(np.array(pin.updateFramePlacement(a, viewer._actual.data, viewer._ee_actual).translation))
            if viewer._ghost is not None:
                self._p_d.append(
                    np.array(pin.updateFramePlacement(n, viewer._ghost.data, viewer._ee_nominal).translation)
                )
            if time.perf_counter() - self._last_path > 0.25:
                viewer.draw_paths(actual=self._p[-4000:], desired=self._p_d[-4000:] or None)
                self._last_path = time.perf_counter()

    def finish(self, result, *, animate: bool = True) -> None:
        """After the run: draw the full paths and (by default) load it as a meshcat animation, not auto-played."""
        if animate:
            self.viewer.animate(result, speed=self.speed, fps=self.fps, play=False, paths=self.paths, fit=False)
        elif self.paths:
            self.viewer.draw_paths(result)

    def close(self) -> None:
        """Close the viewer (and stop the server if no other viewer uses it). Idempotent."""
        if self.viewer is not None:
            self.viewer.close()

    def __enter__(self) -> LiveViz:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"LiveViz({self.viewer!r}, speed={self.speed:g}, fps={self.fps:g})"


def _both(live, every: int, callback, user_every: int):
    """One callback for simulate running ``live`` every ``every`` and ``callback`` every ``user_every`` periods."""
    step = math.gcd(every, user_every)
    counter = [0]

    def both(t, q, v, q_d):  # called at step indices k = 0, step, 2 step, ...
        k = counter[0]
        counter[0] += step
        if k % user_every == 0:
            callback(t, q, v, q_d)
        if k % every == 0:
            live(t, q, v, q_d)

    return both, step


def live_callback(viz, dt: float, *, callback=None, callback_every: int = 10, robot=None, nominal=None):
    """Deprecated: ``(callback, callback_every, live)`` for :func:`~hybridctl.simulate`'s ``viz=`` argument.

    Use ``viz.attach(robot, nominal, dt, callback, callback_every)`` of a :class:`LiveViz` or
    :class:`~hybridctl.viz.Viewer` instead (simulate does). ``viz`` is a LiveViz, a Viewer, or
    True (a new Viewer of ``robot`` with ``nominal`` as the ghost); ``live`` is the LiveViz, for
    ``live.finish(result)`` after the run.
    """
    warnings.warn(
        "hybridctl.viz.live_callback is deprecated; pass a hybridctl.viz.LiveViz or Viewer as simulate(viz=...), "
        "which calls its attach(robot, nominal, dt, callback, callback_every)",
        DeprecationWarning,
        stacklevel=2,
    )
    if viz is True:
        if robot is None:
            raise ParameterError("viz=True needs the robot to show")
        live = LiveViz()
    elif isinstance(viz, Viewer):
        live = LiveViz(viz)
    elif isinstance(viz, LiveViz):
        live = viz
    else:
        raise ParameterError(f"viz must be True, a hybridctl.viz.Viewer or LiveViz, got {type(viz).__name__}")
    cb, every = live.attach(robot, nominal, dt, callback=callback, callback_every=callback_every)
    return cb, every, live


__all__ = ["LiveViz", "live_callback"]
