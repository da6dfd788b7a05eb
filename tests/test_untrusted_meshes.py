"""Mesh paths are confined (issue 24, defect 8): a viewer embeds only mesh files under the robot's own folders.

Old outcome (0.2.0, measured): a URDF whose mesh pointed at a file outside its package (here an .stl in another
folder) had that file's bytes embedded in the page ``replay --html`` wrote. Now the mesh is left out, and a
ModelWarning names it; meshes inside the package are drawn as before.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import hybridctl as hc
from hybridctl.errors import ModelWarning

pytest.importorskip("meshcat")
trimesh = pytest.importorskip("trimesh")

SRC = (Path(hc.__file__).resolve().parent.parent / "urdf" / "two_link.urdf").read_text()
SPHERE = '<geometry><sphere radius="0.08"/></geometry>'


def _robot(tmp_path, mesh: str) -> Path:
    (tmp_path / "robot" / "urdf").mkdir(parents=True)
    (tmp_path / "robot" / "meshes").mkdir()
    (tmp_path / "secret").mkdir()
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box.export(tmp_path / "robot" / "meshes" / "inside.stl")
    box.export(tmp_path / "secret" / "private.stl")
    urdf = tmp_path / "robot" / "urdf" / "r.urdf"
    urdf.write_text(SRC.replace(SPHERE, f'<geometry><mesh filename="{mesh}"/></geometry>', 1))
    return urdf


def _meshfiles(html: str) -> int:
    from hybridctl.viz.scene import decode_static_html

    return sum(1 for c in decode_static_html(html) if isinstance(c, dict) and isinstance(c.get("object"), dict)
               for g in c["object"].get("geometries", []) if g.get("type") == "_meshfile")


@pytest.mark.parametrize("where", ["absolute", "relative"])
def test_a_mesh_outside_the_package_is_not_embedded(tmp_path, where):
    mesh = str(tmp_path / "secret" / "private.stl") if where == "absolute" else "../../secret/private.stl"
    robot = hc.load_model(str(_robot(tmp_path, mesh)))
    assert any("private.stl" in g.meshPath for g in robot.visual_model.geometryObjects)  # Pinocchio loads it
    with pytest.warns(ModelWarning, match="private.stl"):
        viewer = hc.viz.Viewer(robot, server=False, out=None)
    with viewer:
        assert _meshfiles(viewer.static_html()) == 0


def test_a_mesh_inside_the_package_is_embedded(tmp_path):
    robot = hc.load_model(str(_robot(tmp_path, "../meshes/inside.stl")))
    with hc.viz.Viewer(robot, server=False, out=None) as viewer:
        assert _meshfiles(viewer.static_html()) >= 1


def test_replay_html_does_not_embed_the_outside_mesh(tmp_path):
    urdf = _robot(tmp_path, str(tmp_path / "secret" / "private.stl"))
    exp = hc.Experiment.from_preset(hc.robots.generic_preset(str(urdf)))
    path = exp.run(exp.controller("ctc"), T=0.02).save(tmp_path / "run.npz")
    with pytest.warns(ModelWarning, match="private.stl"):
        hc.viz.replay(path, html=tmp_path / "v.html", out=None)
    assert _meshfiles((tmp_path / "v.html").read_text()) == 0


def test_replay_html_draws_the_actual_arms_own_meshes(tmp_path):
    """The perturbed (actual) arm is written to the cache, its relative meshes made absolute: they are still the
    package's own and are drawn (the old roots were the cache's and the URDF's folder, so a
    ``<package>/urdf`` + ``<package>/meshes`` arm lost the actual arm's meshes with a false warning)."""
    import warnings

    urdf = _robot(tmp_path, "../meshes/inside.stl")
    exp = hc.Experiment.from_preset(hc.robots.generic_preset(str(urdf)))
    path = exp.run(exp.controller("ctc"), T=0.02).save(tmp_path / "run.npz")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ModelWarning)
        hc.viz.replay(path, html=tmp_path / "v.html", out=None)
    assert _meshfiles((tmp_path / "v.html").read_text()) == 2  # the nominal's and the actual's


def test_a_corrected_inertia_keeps_the_meshes(tmp_path):
    """--fix-inertia writes the corrected URDF to the cache; its relative mesh paths still name the package's
    meshes (they were left relative to the cache, where Pinocchio found nothing)."""
    urdf = _robot(tmp_path, "../meshes/inside.stl")
    text = urdf.read_text().replace('<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>',
                                    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.03"/>', 1)
    urdf.write_text(text)
    with pytest.raises(hc.InertiaError):
        hc.load_model(str(urdf))
    with pytest.warns(ModelWarning):
        robot = hc.load_model(str(urdf), fix_inertia=True)
    assert any(g.meshPath.endswith("inside.stl") for g in robot.visual_model.geometryObjects)
    with hc.viz.Viewer(robot, server=False, out=None) as viewer:
        assert _meshfiles(viewer.static_html()) >= 1


def test_a_mesh_that_cannot_be_loaded_is_said(tmp_path):
    """A mesh file Pinocchio cannot read (here a text file) drops the robot's geometry: the viewer draws a stick
    figure and says why (it did so without a word)."""
    urdf = _robot(tmp_path, "../meshes/notes.stl")
    (tmp_path / "robot" / "meshes" / "notes.stl").write_text("not a mesh\n")
    robot = hc.load_model(str(urdf), load_geometry=False)
    with pytest.warns(ModelWarning, match="geometry could not be loaded.*stick figure"):
        viewer = hc.viz.Viewer(robot, server=False, out=None)
    with viewer:
        assert _meshfiles(viewer.static_html()) == 0


def test_the_geometry_warning_gives_pinocchios_reason_not_its_source_line(tmp_path):
    from hybridctl.models import _pinocchio_message

    exc = RuntimeError("From file: /project/src/mesh_loader/assimp.cpp\nin function: void coal::Loader::load()\n"
                       "at line: 91\nmessage: Could not load resource /etc/hostname\nNo suitable reader found.\n")
    assert _pinocchio_message(exc) == "Could not load resource /etc/hostname No suitable reader found."
    assert _pinocchio_message(RuntimeError("")) == "RuntimeError"
