"""Geometry for the viewer: a robot's meshes from its URDF, stick figures for models without any, frames.

The plant of Eq. (5) is drawn with *its own* geometry (for a :func:`~hybridctl.perturb`-ed arm the
perturbed URDF, so ``length_scale`` scales the meshes and primitives) and the nominal of Eq. (7)
with the nominal geometry. A model loaded without geometry gets it from its URDF; a model without
a URDF (or whose URDF has none) gets a stick figure: spheres at the joints, cylinders between them.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from ..errors import FrameNotFoundError, HybridCtlError
from ..models import RobotModel, build_from_urdf


def _with_geometry(robot: RobotModel) -> RobotModel:
    """``robot`` itself if it has visual geometry; else a copy with geometry from its URDF, or stick figures."""
    if robot.visual_model is not None and robot.visual_model.ngeoms > 0:
        return robot
    visual = collision = None
    if robot.urdf_path is not None and Path(robot.urdf_path).is_file():
        try:
            full = build_from_urdf(
                Path(robot.urdf_path),
                package_dirs=robot.package_dirs,
                name=robot.name,
                lock_joints=robot.locked_joints,
                q_lock=robot.q_lock,
                load_geometry=True,
            )
        except HybridCtlError:
            full = None
        if full is not None and full.visual_model is not None and full.model.nq == robot.model.nq:
            visual, collision = full.visual_model, full.collision_model
    if visual is None or visual.ngeoms == 0:
        visual, collision = _stick_figure(robot.model), None
    return dataclasses.replace(robot, visual_model=visual, collision_model=collision)


def _stick_figure(model: pin.Model, radius: float = 0.03) -> pin.GeometryModel:
    """Spheres at the joints and cylinders between consecutive joints, for a model without geometry."""
    geom = pin.GeometryModel()
    grey, orange = np.array([0.6, 0.6, 0.65, 1.0]), np.array([0.95, 0.5, 0.1, 1.0])
    for j in range(1, model.njoints):
        geom.addGeometryObject(
            pin.GeometryObject(f"joint_{j}", j, pin.SE3.Identity(), coal.Sphere(1.6 * radius), "", np.ones(3),
                               False, orange)
        )
        child = model.jointPlacements[j].translation  # this joint, in its parent joint's frame
        length = float(np.linalg.norm(child))
        if length > 1e-6:
            axis = child / length
            rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).toRotationMatrix()
            placement = pin.SE3(rot, 0.5 * child)
            geom.addGeometryObject(
                pin.GeometryObject(f"link_{j}", int(model.parents[j]), placement, coal.Cylinder(radius, length),
                                   "", np.ones(3), False, grey)
            )
    # the last frame (the tool), drawn as a link from its joint
    for f in model.frames[len(model.frames) - 1 :]:
        p = f.placement.translation
        length = float(np.linalg.norm(p))
        if f.parentJoint > 0 and length > 1e-6:
            rot = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), p / length).toRotationMatrix()
            geom.addGeometryObject(
                pin.GeometryObject("tool", int(f.parentJoint), pin.SE3(rot, 0.5 * p), coal.Cylinder(radius, length),
                                   "", np.ones(3), False, grey)
            )
    return geom


def _frame_id(model: pin.Model, frame) -> int:
    if frame is None:
        return len(model.frames) - 1
    if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
        if not 0 <= int(frame) < len(model.frames):
            raise FrameNotFoundError(f"frame index {frame} out of range [0, {len(model.frames)})")
        return int(frame)
    if not model.existFrame(str(frame)):
        names = [f.name for f in model.frames]
        raise FrameNotFoundError(f"frame {frame!r} is not in model {model.name!r}; its frames are {names}")
    return model.getFrameId(str(frame))


def _frame_positions(model: pin.Model, data: pin.Data, qs: np.ndarray, fid: int | None = None) -> np.ndarray:
    """Origins [m] of frame ``fid`` (shape (N, 3)), or of every frame (shape (N * nframes, 3)) if None."""
    out = []
    for q in qs:
        pin.forwardKinematics(model, data, q)
        if fid is None:
            pin.updateFramePlacements(model, data)
            out.extend(np.array(m.translation) for m in data.oMf)
        else:
            out.append(np.array(pin.updateFramePlacement(model, data, fid).translation))
    return np.array(out).reshape(-1, 3)



__all__ = []
