"""The per-phase funnel (``systems.episode_funnel``): where a lift episode loses an object."""

from pathlib import Path

import numpy as np
import pytest
from pydrake.all import RigidTransform, RotationMatrix

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.perturbation import Perturbation
from systems.episode_funnel import EpisodeRecord, PhaseFunnel, PhaseTimes, RecordEpisode
from systems.lift_episode import BuildLiftEpisode

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"
CONTROLLER = LiftControllerConfig()


def _Funnel(pregrasp):
    episode = BuildLiftEpisode(pregrasp=pregrasp, hand="floating", controller=CONTROLLER)
    record = RecordEpisode(episode)
    phases = PhaseTimes(approach_end_s=0.0, lift_start_s=0.0, squeeze_s=CONTROLLER.squeeze_s,
                        lift_s=CONTROLLER.lift_s, end_s=episode.end_s)
    return record, PhaseFunnel(record, pregrasp, phases)


def test_a_lifted_object_is_not_lost_and_the_record_spans_the_episode():
    cube = LoadPreGrasps(FIXTURE)[0]
    record, funnel = _Funnel(cube)
    assert record.times_s[0] == 0.0 and record.times_s[-1] == pytest.approx(CONTROLLER.duration_s)
    # The floating hand has no approach and no settle; the in-hand error stays small.
    assert set(funnel.in_hand_mm) == {"squeeze", "lift", "hold"}
    assert funnel.success and funnel.lost == [""]
    assert funnel.in_hand_mm["hold"][0] < 15.0 and funnel.rise_m["hold"][0] > 0.10


def test_an_object_left_on_the_table_is_lost_in_the_lift():
    # The fixture's sixth pre-grasp (a cube and a cylinder) leaves the cube behind (measured).
    pair = LoadPreGrasps(FIXTURE)[5]
    record, funnel = _Funnel(pair)
    assert not funnel.success
    assert funnel.lost[0] == "lift" and funnel.lost[1] == ""
    assert funnel.in_hand_mm["squeeze"][0] < 15.0 < funnel.in_hand_mm["lift"][0]
    assert funnel.rise_m["hold"][0] < 0.01


def test_an_object_turned_in_place_shows_in_the_rotation_not_the_distance():
    """A synthetic record: the palm and the cube where planned, the cube turned 30 degrees
    about its own vertical at the end."""
    cube = LoadPreGrasps(FIXTURE)[0]
    X_WO = cube.scene.objects[0].X_WO
    turned = X_WO @ RigidTransform(RotationMatrix.MakeZRotation(np.radians(30.0)))
    times = np.array([0.0, 1.0, 2.0])
    record = EpisodeRecord(times_s=times, X_WH=[cube.X_WH] * 3, X_WO=[[X_WO], [X_WO], [turned]],
                           X_WH_commanded=[None] * 3, success=False, heights_m=[0.0])
    funnel = PhaseFunnel(record, cube, PhaseTimes(approach_end_s=0.0, lift_start_s=0.0,
                                                  squeeze_s=0.5, lift_s=1.0, end_s=2.0))
    assert funnel.in_hand_deg["squeeze"][0] == pytest.approx(0.0, abs=1e-6)
    assert funnel.in_hand_deg["hold"][0] == pytest.approx(30.0, abs=1e-6)
    assert funnel.in_hand_mm["hold"][0] == pytest.approx(0.0, abs=1e-6)


def test_a_hand_placed_at_the_pregrasp_starts_inside_an_object_the_trial_moved():
    # The cube moved 5 mm (the protocol's largest move) along x and y in turn: the enclosing
    # fingers on one side then start inside it; unperturbed they rest on its surface.
    cube = LoadPreGrasps(FIXTURE)[0]
    placed = RecordEpisode(BuildLiftEpisode(pregrasp=cube, hand="floating",
                                            controller=CONTROLLER), until_s=0.0)
    assert len(placed.start_penetration_mm) == 1 and placed.start_penetration_mm[0] < 1.0
    deepest = 0.0
    for offset in ([0.005, 0.0], [-0.005, 0.0], [0.0, 0.005], [0.0, -0.005]):
        moved = Perturbation(offsets_m=[offset], yaws_deg=[0.0], mass_scale=[1.0])
        record = RecordEpisode(BuildLiftEpisode(pregrasp=cube, hand="floating",
                                                controller=CONTROLLER, perturbation=moved),
                               until_s=0.0)
        deepest = max(deepest, record.start_penetration_mm[0])
    assert deepest > 2.0
