"""What the controller measures of the plant's state: sensor noise and delay."""

from __future__ import annotations

import collections

import numpy as np
import pinocchio as pin


class MeasurementModel:
    """``measure(k, t, q, v)`` for :func:`~hybridctl.simulate`: Gaussian noise on q, v and a delay of k periods.

    Noise on q is added in the tangent space (``pin.integrate``), so continuous joints stay valid.
    """

    def __init__(self, model, noise_q: float, noise_v: float, delay: int, seed: int):
        self.model = getattr(model, "model", model)
        self.noise_q, self.noise_v, self.delay = float(noise_q), float(noise_v), int(delay)
        self.rng = np.random.default_rng(seed)
        self.buffer = collections.deque(maxlen=self.delay + 1)

    def __call__(self, k, t, q, v):
        self.buffer.append((q.copy(), v.copy()))
        qm, vm = self.buffer[0]
        if self.noise_q:
            qm = pin.integrate(self.model, qm, self.rng.normal(0.0, self.noise_q, self.model.nv))
        if self.noise_v:
            vm = vm + self.rng.normal(0.0, self.noise_v, self.model.nv)
        return qm, vm


__all__ = ["MeasurementModel"]
