"""What the controller measures of the plant's state: sensor noise and delay."""

from __future__ import annotations

import collections

import numpy as np
import pinocchio as pin


class MeasurementModel:
    """``measure(k, t, q, v)`` for :func:`~hybridctl.simulate`: Gaussian noise on q, v and a delay of k periods.

    Noise on q is added in the tangent space (``pin.integrate``), so continuous joints stay valid. A call with
    k = 0 starts a run: the delay line is emptied and the noise restarts from ``seed``, so one model (e.g. in a
    reused :class:`~hybridctl.experiment.Experiment`) measures every run of the same plant the same way.
    """

    def __init__(self, model, noise_q: float, noise_v: float, delay: int, seed: int):
        self.model = getattr(model, "model", model)
        self.noise_q, self.noise_v, self.delay = float(noise_q), float(noise_v), int(delay)
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        """Empty the delay line and restart the noise from ``seed`` (done by the call with k = 0)."""
        self.rng = np.random.default_rng(self.seed)
        self.buffer = collections.deque(maxlen=self.delay + 1)

    def __call__(self, k, t, q, v):
        if k == 0:
            self.reset()
        self.buffer.append((q.copy(), v.copy()))
        qm, vm = self.buffer[0]
        if self.noise_q:
            qm = pin.integrate(self.model, qm, self.rng.normal(0.0, self.noise_q, self.model.nv))
        if self.noise_v:
            vm = vm + self.rng.normal(0.0, self.noise_v, self.model.nv)
        return qm, vm


__all__ = ["MeasurementModel"]
