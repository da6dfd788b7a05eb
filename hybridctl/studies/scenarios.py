"""Robustness scenarios as data: what varies from one sampled plant to the next, and what the loop suffers.

A :class:`Scenario` names a preset and a distribution of "actual" arms (per-link mass spread, CoM
spread, a payload range at the end effector, an optional global mass/length scale), the disturbance
scale, sensor noise on q and v, a measurement delay of k control periods, whether torques are
clamped to the effort limits, and the horizon. ``sample(i, seed)`` draws sample i's plant parameters
reproducibly (sample i of seed s is the same whatever the backend, worker or order).

Each preset has a ``<preset>/default`` scenario; more are listed in :data:`SCENARIOS`, among them
``two_link/paper`` (the paper's Case 1/2 plant, no randomness).
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..errors import ModelNotFoundError, ModelWarning, ParameterError
from ..models import erd_robot_names
from ..robots import presets, resolve, unmodelled_defaults, unmodelled_source


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A distribution of plants and loop conditions for one preset.

    Attributes
    ----------
    name: "preset/variant".
    preset: preset name.
    mass_spread: ± relative per-link mass spread (uniform).
    com_spread: per-axis CoM shift range [m] (uniform ±).
    payload: (low, high) payload range [kg] (uniform), at the preset's end-effector frame.
    mass_scale, length_scale: global factors (the paper's 2.0 and 1.2 for ``two_link/paper``).
    disturbance_scale: multiplies the preset's disturbance.
    noise_q, noise_v: std of white Gaussian measurement noise on q [rad] and v [rad/s].
    delay: measurement delay in control periods (the controller sees the state of k periods ago).
    torque_limits: clamp to the URDF effort limits.
    T: horizon [s] (None: the campaign's --duration).
    plant: the simulator (a key of :data:`hybridctl.plants.REGISTRY`).
    unmodelled: joint damping, armature and friction only the plant has (None: none), as for
        :func:`hybridctl.plants.unmodelled_spec`; ``notes`` say where the values come from.
    substeps: the plant's integration steps per control period (None: the plant's default).
    notes: free text (sources of the values).
    """

    name: str
    preset: str
    mass_spread: float = 0.2
    com_spread: float = 0.005
    payload: tuple[float, float] = (0.0, 0.0)
    mass_scale: float = 1.0
    length_scale: float = 1.0
    disturbance_scale: float = 1.0
    noise_q: float = 0.0
    noise_v: float = 0.0
    delay: int = 0
    torque_limits: bool = True
    T: float | None = None
    plant: str = "pinocchio"
    unmodelled: dict | None = None
    substeps: int | None = None
    notes: str = ""

    def sample(self, index: int, seed: int) -> dict:
        """Plant parameters of sample ``index`` for campaign ``seed`` (JSON-serialisable, reproducible)."""
        ss = np.random.SeedSequence([int(seed), int(index)])
        rng = np.random.default_rng(ss)
        lo, hi = self.payload
        payload = float(rng.uniform(lo, hi)) if hi > lo else float(lo)
        return {"index": int(index), "seed": int(seed), "perturb_seed": int(rng.integers(0, 2**31 - 1)),
                "noise_seed": int(rng.integers(0, 2**31 - 1)), "payload": payload,
                "mass_spread": self.mass_spread, "com_spread": self.com_spread, "mass_scale": self.mass_scale,
                "length_scale": self.length_scale}


def _default(p) -> Scenario:
    preset = p.name
    if p.paper:
        return Scenario(name=f"{preset}/default", preset=preset, mass_spread=0.2, com_spread=0.0,
                        mass_scale=2.0, length_scale=1.2, torque_limits=False)
    payload = p.payload_fraction * p.rated_payload
    return Scenario(name=f"{preset}/default", preset=preset, mass_spread=p.mass_spread, com_spread=p.com_spread,
                    payload=(0.0, 2 * payload))


def _variants(p) -> dict[str, Scenario]:
    """The scenarios of one preset ``p``: default, noisy, delayed, heavy and (where every joint has an effort
    limit to scale them from) unmodelled."""
    name = p.name
    base = _default(p)
    out = {base.name: base,
           f"{name}/noisy": dataclasses.replace(base, name=f"{name}/noisy", noise_q=1e-4, noise_v=1e-3),
           f"{name}/delayed": dataclasses.replace(base, name=f"{name}/delayed", delay=2),
           f"{name}/heavy": dataclasses.replace(base, name=f"{name}/heavy", mass_spread=0.4, disturbance_scale=3.0)}
    try:
        spec = unmodelled_defaults(p)
    except ParameterError:  # a generic robot without effort limits: no rule to scale them from
        return out
    # the joint friction, damping and rotor inertia real arms have (not a URDF's own <dynamics>); the smooth
    # friction law of the Pinocchio plant is stiff on light wrists, hence 10 RK4 steps per period
    out[f"{name}/unmodelled"] = dataclasses.replace(
        base, name=f"{name}/unmodelled", unmodelled=spec, substeps=10, notes=unmodelled_source(name))
    return out


def _build() -> dict[str, Scenario]:
    out = {}
    with warnings.catch_warnings():  # the registry loads every preset: what a file says is for the robot one runs
        warnings.simplefilter("ignore", ModelWarning)
        for name in presets:
            out.update(_variants(presets[name]))
    out["two_link/paper"] = Scenario(name="two_link/paper", preset="two_link", mass_spread=0.0, com_spread=0.0,
                                     mass_scale=2.0, length_scale=1.2, torque_limits=False)
    return out


_CACHE: dict[str, Scenario] = {}


def scenarios() -> dict[str, Scenario]:
    """All shipped scenarios, name -> Scenario."""
    if not _CACHE:
        _CACHE.update(_build())
    return dict(_CACHE)


def get(name: str, robot: str | None = None, *, preset=None) -> Scenario:
    """A scenario by name; a bare variant ("default") is taken for ``robot``. Unknown: lists the valid ones.

    A robot that is not a preset but an example-robot-data name (``"ur10/delayed"``) gets the same variants on its
    generic preset: ``preset`` where the caller resolved it already, else :func:`hybridctl.robots.resolve`. A
    ``preset`` of that name that is not the registered one (a URDF's generic preset, a preset with other model
    options) gets the variants of its own."""
    all_ = scenarios()
    key = name if "/" in name or robot is None else f"{robot}/{name}"
    owner = key.rpartition("/")[0]
    own = preset is not None and preset.name == owner and (owner not in presets or presets[owner] != preset)
    if key in all_ and not own:
        return all_[key]
    if own or (owner and owner not in presets and owner in erd_robot_names()):
        generic = _variants(preset if preset is not None and preset.name == owner else resolve(owner))
        if key in generic:
            return generic[key]
        if key in all_:  # two_link/paper, for a two_link with other model options
            return all_[key]
        all_ = generic
    raise ModelNotFoundError(f"unknown scenario {key!r}; valid scenarios are {sorted(all_)}")


__all__ = ["Scenario", "scenarios", "get"]
