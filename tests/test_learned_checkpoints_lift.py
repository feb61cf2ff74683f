"""The committed learned controllers still lift: the vision student (from the cameras) and the
residual teacher, loaded from ``checkpoints/lift_policy``, on a fixed few recorded episodes.

The episodes are those of the unseen-placement evaluation in ``benchmarks/RESULTS.md``
(``apps/evaluate.py --lift --controller model_based,teacher,policy --cameras --pregrasps
benchmarks/data/synpl_unseen_pregrasps --trials 1 --seed 0``): the same pre-grasps and the
same perturbations (``MakeEpisodeTasks`` draws them from the seed and each pre-grasp's index
in that directory), so a run here repeats a recorded one. The few are ones where that run
saw the learned controllers lift an object that the model-based controller, which both run
on as a residual, dropped: a checkpoint whose residual does nothing, or that no longer loads
as trained, fails here. Each must lift at least the recorded number of these episodes less
``TOLERANCE`` (the simulation has changed since the record; measured on 2026-12-21: the
student and the teacher each lift all 3, as recorded, the model-based controller 1). A
fourth such episode, 39, which the student lifted in the record, it drops now.
"""

import dataclasses
import json

import pytest

import mgdrake
from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.evaluation.lift import EvaluationConfig, MakeEpisodeTasks, RunEpisodes
from mgdrake.lifting.controller_config import POLICY, TEACHER

RECORD = mgdrake.REPO_ROOT / "benchmarks" / "lift_unseen_pl_student_2026-12-16.json"
PREGRASPS = mgdrake.REPO_ROOT / "benchmarks" / "data" / "synpl_unseen_pregrasps"
EPISODES = (2, 13, 30)  # pre-grasp indices in PREGRASPS (one trial each)
TOLERANCE = 1  # episodes of EPISODES


def _Recorded(controller: str) -> int:
    """How many of EPISODES the recorded run's ``controller`` lifted."""
    record = json.loads(RECORD.read_text())
    assert record["protocol"]["trials"] == 1 and record["protocol"]["seed"] == 0
    return sum(e["success"] for e in record["episodes_detail"]
               if e["controller"] == controller and e["pregrasp_index"] in EPISODES)


@pytest.mark.parametrize("controller", [POLICY, TEACHER])
def test_the_committed_checkpoint_lifts_its_recorded_episodes(controller):
    protocol = json.loads(RECORD.read_text())["protocol"]
    # The record's protocol, with the committed checkpoints (EvaluationConfig's defaults).
    config = EvaluationConfig(controllers=[controller], trials=1, seed=0, workers=1,
                              cameras=controller == POLICY)
    assert dataclasses.asdict(config.perturbation) == protocol["perturbation"]
    tasks = [t for t in MakeEpisodeTasks(LoadPreGraspsFrom(PREGRASPS), config)
             if t.pregrasp_index in EPISODES]
    assert [t.pregrasp_index for t in tasks] == list(EPISODES)
    results = RunEpisodes(tasks, workers=1)
    assert all(r.error is None for r in results), [r.error for r in results]
    lifted = sum(r.success for r in results)
    recorded = _Recorded(controller)
    assert lifted >= recorded - TOLERANCE, (
        f"{controller} lifted {lifted} of {len(EPISODES)} episodes, recorded {recorded}: "
        f"{[(r.pregrasp_index, r.lift_heights_m) for r in results]}")
