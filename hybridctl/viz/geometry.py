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
from ..models import RobotModel, build_from_urdf, cache_dir, source_dirs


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


def mesh_roots(robot: RobotModel) -> tuple[Path, ...]:
    """The folders a robot's meshes may come from: its package folders, its URDF's folder and, for the usual
    ``<package>/urdf/robot.urdf`` layout, the package folder above it. A folder that holds the user's home (``/``,
    ``/home``, the home itself) is never a root: a URDF lying there does not make the whole home a package. Nor is
    hybridctl's cache, where the copies it writes lie (a perturbed arm, corrected inertias): a copy names its
    meshes by absolute path and carries its source's package folders (:func:`hybridctl.models.source_dirs`)."""
    cands = [Path(d) for d in robot.package_dirs]
    if robot.urdf_path is not None:
        cands.extend(Path(d) for d in source_dirs(robot.urdf_path))
    cache = cache_dir().resolve()
    ours = (cache, cache.parent) if cache.parent.name == "hybridctl" else (cache,)  # ~/.cache/hybridctl/urdf
    try:
        home = Path.home().resolve()
    except (RuntimeError, OSError):  # pragma: no cover - no home
        home = None
    roots: list[Path] = []
    for c in cands:
        try:
            r = c.resolve()
        except OSError:
            continue
        if r == Path(r.anchor) or (home is not None and (home == r or r in home.parents)) or r in ours:
            continue
        if r not in roots:
            roots.append(r)
    return tuple(roots)


def _mesh_file(obj) -> str | None:
    """The file of a mesh geometry object (None for a primitive: a box, cylinder, sphere ...)."""
    path = obj.meshPath
    if not path or path.upper() in ("BOX", "CYLINDER", "SPHERE", "CAPSULE", "CONE", "PLANE", "HALFSPACE"):
        return None
    return path


def _confined(geometry, roots) -> tuple:
    """(geometry without the meshes outside ``roots``, or the same object when none is; those meshes' files)."""
    if geometry is None or geometry.ngeoms == 0:
        return geometry, []
    keep, outside = [], []
    for obj in geometry.geometryObjects:
        path = _mesh_file(obj)
        if path is not None:
            try:
                real = Path(path).resolve()
            except (OSError, RuntimeError):
                real = None
            if real is None or not any(real == r or r in real.parents for r in roots):
                outside.append(path)
                continue
        keep.append(obj)
    if not outside:
        return geometry, []
    new = pin.GeometryModel()
    for obj in keep:
        new.addGeometryObject(obj)
    return new, outside


def confine_meshes(robot: RobotModel) -> RobotModel:
    """``robot`` with only the meshes under its own package roots (:func:`mesh_roots`), visual and collision: a viewer
    embeds the bytes of every mesh file it draws (``replay --html`` writes them into the page), so a URDF, or a
    run.npz naming one, that points a mesh at another readable file would carry that file to whoever gets the page.
    Meshes elsewhere are left out (a :class:`~hybridctl.errors.ModelWarning` names them); with no visual geometry
    left, the arm is a stick figure."""
    roots = mesh_roots(robot)
    visual, out_v = _confined(robot.visual_model, roots)
    collision, out_c = _confined(robot.collision_model, roots)
    if not out_v and not out_c:
        return robot
    import warnings

    from ..errors import ModelWarning

    outside = sorted(set(out_v + out_c))
    warnings.warn(f"{robot.name!r}: {len(outside)} mesh file(s) outside the robot's package folders "
                  f"{[str(r) for r in roots]} are not drawn nor embedded: {outside[:5]}", ModelWarning, stacklevel=3)
    if visual is None or visual.ngeoms == 0:
        visual = _stick_figure(robot.model)
    if collision is not None and collision.ngeoms == 0:
        collision = None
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
