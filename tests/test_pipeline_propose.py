"""Pipeline proposal stage: ranking by trial lifts, and a clear error when nothing survives."""

from pathlib import Path

import pytest

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.grasp.synthesis import SynthesisConfig
from mgdrake.pipeline.propose import (
    NoPreGraspError,
    ProposalConfig,
    ProposePreGrasps,
    RankBySimulatedLift,
)
from mgdrake.scene import SampleTabletopScene

FIXTURE = Path(__file__).with_name("data") / "pregrasps_small.yaml"


def test_trial_lifts_rank_the_grasps_that_hold_first():
    pregrasps = LoadPreGrasps(FIXTURE)[4:8]  # cube + cylinder pre-grasps
    ranked = RankBySimulatedLift(pregrasps, controller="direct")
    keys = [(-g.metrics["trial_lift_success"], -g.metrics["trial_lift_min_m"]) for g in ranked]
    assert keys == sorted(keys)
    # The direct lift (no squeeze) drops these DFC grasps: every trial records a failure.
    assert all(g.metrics["trial_lift_success"] == 0.0 for g in ranked)
    squeezed = RankBySimulatedLift(pregrasps, controller="squeeze")
    assert squeezed[0].metrics["trial_lift_success"] == 1.0
    assert squeezed[0].metrics["trial_lift_min_m"] >= 0.10


def test_a_budget_too_small_for_any_grasp_is_a_clear_error():
    scene = SampleTabletopScene(["cube", "cylinder"], seed=0)
    config = ProposalConfig(synthesis=SynthesisConfig(batch_size=4, langevin_steps=5,
                                                      refine_steps=5))
    with pytest.raises(NoPreGraspError, match="cube"):
        ProposePreGrasps(scene, config=config, seed=0, progress=lambda line: None)


def test_each_attempt_draws_a_new_batch_until_the_budget_is_spent():
    scene = SampleTabletopScene(["cube", "cylinder"], seed=0)
    config = ProposalConfig(attempts=2, synthesis=SynthesisConfig(
        batch_size=4, langevin_steps=5, refine_steps=5))
    lines = []
    with pytest.raises(NoPreGraspError, match="2 batches"):
        ProposePreGrasps(scene, config=config, seed=0, progress=lines.append)
    assert sum(line.startswith("dfc:") for line in lines) == 2
    assert any(line.startswith("attempt 2 of 2") for line in lines)


def test_a_batch_with_a_lifting_candidate_ends_the_attempts(monkeypatch):
    import mgdrake.pipeline.propose as propose
    fixtures = LoadPreGrasps(FIXTURE)[4:8]  # cube + cylinder pre-grasps
    seeds = []

    def Sample(scene, *, config, seed):
        seeds.append(seed)
        return [] if len(seeds) == 1 else list(fixtures)  # the first batch yields nothing

    monkeypatch.setattr(propose, "SampleCandidates", Sample)
    config = ProposalConfig(attempts=3, optimize=False, simulate_top_k=4,
                            lift_controller="squeeze")
    ranked, info = ProposePreGrasps(fixtures[0].scene, config=config, seed=5,
                                    progress=lambda line: None)
    assert info["attempts"] == 2 and len(seeds) == 2 and seeds[0] != seeds[1]
    assert len(ranked) == 4 and ranked[0].metrics["trial_lift_success"] == 1.0


def test_the_warm_started_sampler_proposes_through_the_committed_checkpoint():
    # Too small a budget to accept anything: the proposal stage reaches the diffusion
    # samples and DFC, and reports that nothing survived, naming the sampler's scene.
    scene = SampleTabletopScene(["cube", "cylinder"], seed=0)
    config = ProposalConfig(sampler="diffusion+dfc", attempts=1, synthesis=SynthesisConfig(
        batch_size=4, langevin_steps=5, refine_steps=5))
    lines = []
    with pytest.raises(NoPreGraspError, match="cube"):
        ProposePreGrasps(scene, config=config, seed=0, progress=lines.append)
    assert any("diffusion+dfc" in line for line in lines), lines


def test_batches_are_drawn_until_enough_candidates_lift(monkeypatch):
    import mgdrake.pipeline.propose as propose
    fixtures = LoadPreGrasps(FIXTURE)[4:8]  # cube + cylinder pre-grasps
    monkeypatch.setattr(propose, "SampleCandidates",
                        lambda scene, *, config, seed: LoadPreGrasps(FIXTURE)[4:8])

    def Attempts(min_lifting):
        config = ProposalConfig(attempts=3, optimize=False, simulate_top_k=4,
                                lift_controller="squeeze", min_lifting=min_lifting)
        ranked, info = ProposePreGrasps(fixtures[0].scene, config=config, seed=5,
                                        progress=lambda line: None)
        return info["attempts"], sum(g.metrics["trial_lift_success"] > 0 for g in ranked)

    attempts, lifting = Attempts(1)
    assert attempts == 1 and 1 <= lifting < 4  # some of the four lift, not all
    # Asking for one more than a batch gives draws a second batch (the same grasps again).
    assert Attempts(lifting + 1) == (2, 2 * lifting)


def test_the_warm_start_points_the_fingers_where_the_arm_s_dfc_chains_start(monkeypatch):
    """On the arm the synthesis starts its chains with the fingers away from the UR10e's base;
    the diffusion samples that warm-start it are drawn in the same range of directions."""
    import numpy as np

    from mgdrake.diffusion import warm_start
    from mgdrake.diffusion.canonical import PalmYaw
    from mgdrake.pipeline.propose import ARM_FINGER_DIRECTION, ArmProposalConfig

    starts = []
    monkeypatch.setattr(warm_start, "SynthesizePreGrasps",
                        lambda hand, scene, **kwargs: starts.append(kwargs["initial"]) or [])
    synthesis = ArmProposalConfig(2, sampler="diffusion+dfc").synthesis
    assert synthesis.finger_direction == ARM_FINGER_DIRECTION
    scene = SampleTabletopScene(["cube", "cylinder"], seed=0)
    warm_start.WarmStartedDfcSampler(config=synthesis).sample(scene, 16, seed=3)
    yaw = np.degrees(PalmYaw(starts[0].R_WH.numpy(), np.array([0.0, 0.0, 1.0])))
    heading = np.degrees(np.arctan2(ARM_FINGER_DIRECTION[1], ARM_FINGER_DIRECTION[0]))
    off = (yaw - heading + 180.0) % 360.0 - 180.0
    assert np.abs(off).max() <= synthesis.finger_spread_deg + 2.0  # the model's own error
    assert off.std() > synthesis.finger_spread_deg / 4  # spread over the range, not one yaw


def test_the_warm_start_falls_back_to_dfc_beyond_the_model_s_object_count(monkeypatch):
    from mgdrake.diffusion import warm_start

    calls = []
    monkeypatch.setattr(warm_start, "SynthesizePreGrasps",
                        lambda hand, scene, **kwargs: calls.append(kwargs) or [])
    sampler = warm_start.WarmStartedDfcSampler()
    many = sampler.diffusion.config.denoiser.max_objects + 1
    scene = SampleTabletopScene(["cube", "cube", "cube", "cube", "cube"][:many], seed=0)
    assert sampler.sample(scene, 4, seed=1) == []
    assert calls[0]["method"] == "dfc" and "initial" not in calls[0]
