"""Where the reach leaves the fingers: off their contacts where they stay clear, else on them."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.hand.hand_model import HandModel
from mgdrake.lifting.contacts import LinkFinger, PreGraspContactGeometry
from mgdrake.planning.ik import SolveArmIk, UnreachableError
from mgdrake.planning.planning_plant import MakePlanningPlant
from mgdrake.pipeline.arrival import (
    FallbackOpenings,
    FreeFingers,
    OpenedFingers,
    RepelledFingers,
    RetractedFingers,
)
from mgdrake.robot import ARM_INSTANCE, HAND_INSTANCE
from mgdrake.station import Scenario

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


@pytest.fixture(scope="module")
def at_pregrasp():
    """The first fixture pair the arm reaches, with the arm's configuration at it."""
    for pregrasp in [p for p in LoadPreGrasps(FIXTURE) if len(p.scene.objects) == 2]:
        diagram, planning = MakePlanningPlant(pregrasp.scene)
        context = planning.GetMyContextFromRoot(diagram.CreateDefaultContext())
        planning.SetPositions(context, planning.GetModelInstanceByName(ARM_INSTANCE),
                              Scenario().arm_positions)
        try:
            q = SolveArmIk(planning, context, pregrasp.X_WH, pregrasp.finger_positions)
        except UnreachableError:
            continue
        return pregrasp, planning, context, q
    raise AssertionError("no fixture pre-grasp is reachable")


def _Fingers(planning, q, fingers):
    """The plant's positions at ``q`` with the 22 finger joints set."""
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    q = np.array(q)
    for name, value in zip(HandModel().finger_joints, fingers):
        q[planning.GetJointByName(name, hand).position_start()] = value
    return q


def _Distance(planning, context, q) -> float:
    planning.SetPositions(context, q)
    query = planning.get_geometry_query_input_port().Eval(context)
    return min(p.distance for p in query.ComputeSignedDistancePairwiseClosestPoints(0.01))


def test_free_fingers_open_and_stay_clear(at_pregrasp):
    pregrasp, planning, context, q = at_pregrasp
    own = np.asarray(pregrasp.finger_positions)
    fingers = FreeFingers(planning, context, q, own,
                          [OpenedFingers(own, s) for s in FallbackOpenings(0.2)])
    # Each finger is the grasp's own or opened by one of the shares, as a whole.
    share = np.zeros(len(own))
    for k, name in enumerate(HandModel().finger_joints):
        same = [j for j, other in enumerate(HandModel().finger_joints) if other[:2] == name[:2]]
        candidates = [s for s in (0.0, *FallbackOpenings(0.2))
                      if np.allclose(fingers[same], OpenedFingers(own, s)[same])]
        assert candidates, name
        share[k] = max(candidates)
    assert (share > 0).any()
    # All the opened fingers together keep clear of everything the closed ones did not touch.
    assert _Distance(planning, context, _Fingers(planning, q, fingers)) >= min(
        0.0, _Distance(planning, context, _Fingers(planning, q, own)))


def test_fingers_that_would_push_into_an_object_keep_their_contacts(at_pregrasp):
    pregrasp, planning, context, q = at_pregrasp
    own = np.asarray(pregrasp.finger_positions)
    # "Opening" by a negative share closes every finger further, into the objects.
    fingers = FreeFingers(planning, context, q, own, [OpenedFingers(own, -0.5)])
    assert not np.allclose(fingers, OpenedFingers(own, -0.5))
    assert np.isclose(fingers, own).sum() >= 4  # at least one whole finger stayed


def test_retracted_fingers_back_their_contacts_off_along_the_normals(at_pregrasp):
    pregrasp, planning, context, q = at_pregrasp
    own = np.asarray(pregrasp.finger_positions)
    geometry = PreGraspContactGeometry(planning, pregrasp)
    retracted = RetractedFingers(planning, context, q, pregrasp, 0.003)
    moved = dataclasses.replace(pregrasp, q=retracted.tolist())
    fingers = np.concatenate([[LinkFinger(link) is not None for link in g.links]
                              for g in geometry])
    before = np.concatenate([g.gap for g in geometry])[fingers]
    after = np.concatenate([g.gap for g in PreGraspContactGeometry(planning, moved)])[fingers]
    # Every finger contact leaves its surface by about the 3 mm asked (the damped solve and the
    # surface's curvature take a little off; where a coupled finger has two contacts, the
    # least-squares compromise moves one of them further), and the couplings hold.
    assert len(before) >= 2
    moved_off = after - before
    assert moved_off.min() >= 0.003 - 0.0012
    assert np.median(moved_off) == pytest.approx(0.003, abs=0.0006)
    assert moved_off.max() <= 2 * 0.003
    for follower, leader, ratio, _ in HandModel().couplings:
        assert retracted[follower] == pytest.approx(ratio * retracted[leader])
    assert not np.allclose(retracted, own)


def _FingerClearance(planning, context, q, prefix: str) -> float:
    """The smallest signed distance from one finger's links to anything at ``q``."""
    hand = planning.GetModelInstanceByName(HAND_INSTANCE)
    bodies = {planning.GetJointByName(name, hand).child_body().index()
              for name in HandModel().finger_joints if name.startswith(prefix)}
    planning.SetPositions(context, q)
    query = planning.get_geometry_query_input_port().Eval(context)
    inspector = query.inspector()
    return min([0.01] + [
        pair.distance for pair in query.ComputeSignedDistancePairwiseClosestPoints(0.01)
        if bodies & {planning.GetBodyFromFrameId(inspector.GetFrameId(g)).index()
                     for g in (pair.id_A, pair.id_B)}])


def test_repelled_fingers_leave_everything_they_press_into(at_pregrasp):
    pregrasp, planning, context, q = at_pregrasp
    own = np.asarray(pregrasp.finger_positions)
    pressed = OpenedFingers(own, -0.15)  # every finger closed further, into what it touches
    repelled = RepelledFingers(planning, context, q, pressed, min_gap=0.001)
    prefixes = dict.fromkeys(name[:2] for name in HandModel().finger_joints)
    before = {p: _FingerClearance(planning, context, _Fingers(planning, q, pressed), p)
              for p in prefixes}
    after = {p: _FingerClearance(planning, context, _Fingers(planning, q, repelled), p)
             for p in prefixes}
    assert min(before.values()) < 0.0  # the test starts from fingers inside an object
    # Every finger that was inside or near something ends clear of it (each finger alone:
    # the planning plant ignores the hand's contacts with itself).
    for prefix in prefixes:
        assert after[prefix] >= 0.0009, (prefix, before, after)
    for follower, leader, ratio, _ in HandModel().couplings:
        assert repelled[follower] == pytest.approx(ratio * repelled[leader])
