"""A user's mesh keeps the size it is given, from the scene through every stage.

The scale chosen for a mesh file (given, or chosen from its size: millimetres, or too large
for the hand) is the one every stage's ``ObjectSpec`` carries: the spec records the factor
applied to the file, so a pre-grasp that names the file and that scale rebuilds the object
the synthesis saw.
"""

import json

import pytest
import trimesh

from mgdrake.errors import ObjectTooLargeError
from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.objects import GetObjectSpec
from mgdrake.pipeline.run import MakePipelineScene, SceneRequest
from mgdrake.pipeline.user_meshes import AUTO_SIZE, MILLIMETRE
from mgdrake.scene import SceneObject

from conftest import LoadApp

plan_and_lift = LoadApp("plan_and_lift")

# Just over the largest object the hand takes (10 cm), as the scanned can of the report.
JUST_TOO_LARGE = (0.102, 0.06, 0.05)  # m


def _Box(path, size, *, units: float = 1.0):
    """Writes a box of ``size`` metres to ``path``, in ``units`` per metre."""
    trimesh.creation.box([units * s for s in size]).export(path)
    return str(path)


@pytest.mark.parametrize("how, extent", [(dict(scale=0.7), 0.0714),
                                         (dict(target_size=0.07), 0.07)])
def test_the_scale_a_spec_records_rebuilds_it(tmp_path, how, extent):
    path = _Box(tmp_path / "can.stl", JUST_TOO_LARGE)
    spec = GetObjectSpec(path, **how)
    assert spec.extent == pytest.approx(extent, abs=1e-6)
    # What a pre-grasp or a dataset keeps: the path and the spec's scale.
    again = SceneObject(name=path, scale=spec.scale).Spec()
    assert again == spec
    with pytest.raises(ObjectTooLargeError, match="10.2 cm across"):
        SceneObject(name=path).Spec()


def test_a_file_in_millimetres_is_detected_and_scale_overrides_it(tmp_path):
    path = _Box(tmp_path / "block.stl", (0.05, 0.04, 0.03), units=1000.0)  # 50 "m" across
    warnings = []
    scene = MakePipelineScene(SceneRequest(objects=[path, "cube"]), seed=0,
                              warn=warnings.append)
    assert scene.objects[0].scale == MILLIMETRE and scene.objects[1].scale is None
    assert scene.Specs()[0].extent == pytest.approx(0.05, abs=1e-6)
    assert any("taken as millimetres" in w for w in warnings), warnings
    # An explicit scale is used as given, with no warning.
    warnings.clear()
    scene = MakePipelineScene(SceneRequest(objects=[path], scale=0.0016), seed=0,
                              warn=warnings.append)
    assert scene.Specs()[0].extent == pytest.approx(0.08, abs=1e-6) and not warnings
    # Millimetres and then too large for the hand: both, in one factor.
    large = _Box(tmp_path / "crate.stl", (0.15, 0.05, 0.05), units=1000.0)
    scene = MakePipelineScene(SceneRequest(objects=[large]), seed=0, warn=warnings.append)
    assert scene.Specs()[0].extent == pytest.approx(AUTO_SIZE, abs=1e-6)
    assert scene.objects[0].scale == pytest.approx(MILLIMETRE * AUTO_SIZE / 0.15)


@pytest.mark.parametrize("units", [1.0, 1000.0], ids=["metres", "millimetres"])
def test_a_mesh_just_over_the_limit_runs_through_every_stage(tmp_path, capsys, units):
    # Synthesis, the program, the metrics, the reach and the lift on a 10.2 cm box, which
    # the scene rescales to 7 cm: every stage must see it at 7 cm (a stage that re-read
    # the file at its own size refused it as too large). A tiny DFC budget on one object.
    path = _Box(tmp_path / "can.stl", JUST_TOO_LARGE, units=units)
    report, saved = tmp_path / "run.json", tmp_path / "pregrasps.yaml"
    code = plan_and_lift.main([
        "--objects", path, "--seed", "1", "--no-cameras", "--arm-trials", "1", "--rounds", "1",
        "--scenario_text", "{proposal: {batch_size: 16, steps: 200, refine_steps: 50}}",
        "--report", str(report), "--save-pregrasps", str(saved)])
    out, err = capsys.readouterr()
    assert code in (0, 1), err  # it ran: 0 lifted, 1 dropped (a result, not an error)
    assert "rescaling it to 7 cm" in out
    assert ("taken as millimetres" in out) == (units == 1000.0)
    data = json.loads(report.read_text())
    assert data["success"] == (code == 0) and len(data["trials"]) == 1
    assert data["reach"]["planned"] and data["pregrasp"]["PN_mm"] < 1.0
    assert set(data["pregrasp"]) >= {"Q1", "PN_mm"}
    # The pre-grasps name the file and the scale that gives the object the stages saw.
    for pregrasp in LoadPreGrasps(saved):
        (spec,) = pregrasp.scene.Specs()
        assert spec.extent == pytest.approx(AUTO_SIZE, abs=1e-6)
