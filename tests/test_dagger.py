"""DAgger distillation: the teacher as expert, aggregation, fitting, checkpoints and resume.

Episodes render one 64x48 camera for 0.1-0.2 s (the cheap stand-in for ``WithCameras``'s
three 160x120 cameras over 1.8 s); everything else is the real path.
"""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from pydrake.all import DiagramBuilder, Simulator

from mgdrake.grasp.pregrasp import LoadPreGrasps
from mgdrake.learning.dagger import (
    ActionError,
    DaggerConfig,
    DaggerEpisodeTask,
    DaggerError,
    FitStudent,
    RunEpisode,
    Samples,
    StudentConfigFor,
    TeacherExpert,
)
from mgdrake.lifting.observations import ObservationLayout
from mgdrake.lifting.perturbation import Perturbation
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyCheckpoint,
    PolicyConfig,
    SavePolicyCheckpoint,
)
from systems.lift_episode import EpisodeScenario
from systems.lift_policy import LiftPolicySystem
from systems.lifting_station import (
    LiftingStationConfig,
    LiftingStationPlant,
    MakeLiftingStation,
)

from conftest import LoadApp

distill_main = LoadApp("distill_policy").main

FIXTURE = Path(__file__).parent / "data" / "pregrasps_small.yaml"
CUBE_AND_CYLINDER = 4
STEPS = 5  # a 0.1 s episode at 50 Hz: updates at 0, 0.02, ..., 0.08
torch.set_num_threads(1)


def _Teacher() -> LiftPolicy:
    torch.manual_seed(0)
    teacher = LiftPolicy(PolicyConfig(hidden_sizes=[32]))
    with torch.no_grad():  # visible actions that depend on the state
        teacher.actor[-1].weight.normal_(0.0, 0.05)
    return teacher


def _Config(teacher: LiftPolicy, **kwargs) -> DaggerConfig:
    values = dict(pregrasps=str(FIXTURE), episode_s=0.1, epochs=5, batch_size=8)
    config = DaggerConfig(student=StudentConfigFor(teacher.config, hidden_sizes=[32],
                                                   num_points=32, point_feature_size=16),
                          **{**values, **kwargs})
    config.cameras = config.cameras[:1]
    config.cameras[0].width, config.cameras[0].height = 64, 48
    config.point_cloud.num_points = 128
    return config.Validate()


def _Rows(out: Path) -> list[dict]:
    with (out / "log.csv").open() as f:
        return list(csv.DictReader(f))


def _Shard(out: Path, iteration: int) -> Samples:
    return Samples.Load(out / "data" / f"iteration_{iteration:04d}.safetensors")[0]


@pytest.fixture(scope="module")
def teacher_dir(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("teacher")
    SavePolicyCheckpoint(path, policy=_Teacher())
    return path


@pytest.fixture(scope="module")
def run(tmp_path_factory, teacher_dir) -> Path:
    """Two iterations of two episodes, started through the CLI with a small-camera config."""
    root = tmp_path_factory.mktemp("dagger")
    (root / "config.yaml").write_text(_Config(_Teacher()).to_yaml())
    assert distill_main(["--teacher", str(teacher_dir), "--out", str(root / "run"),
                         "--config", str(root / "config.yaml"), "--iterations", "2",
                         "--episodes-per-iteration", "2", "--seed", "3"]) == 0
    return root / "run"


def test_teacher_expert_sees_the_teachers_observation_and_overrides_the_network():
    teacher = _Teacher()
    pregrasp = LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("lifting_station", MakeLiftingStation(LiftingStationConfig(
        station=EpisodeScenario(pregrasp, Perturbation.Identity(2), hand="floating"))))
    plant = LiftingStationPlant(station)
    step = TeacherExpert(teacher)(plant, pregrasp)
    student_layout = ObservationLayout("student", 2)
    size = sum(n for _, n in student_layout)
    fixed = np.linspace(-0.5, 0.5, 24)
    seen = []

    def Hook(context, observation, action, log_prob, value):
        # The student's part of the teacher observation, as a student system computes it.
        student = {name: observation[name] for name, _ in student_layout}
        student["vector"] = observation["vector"][:size]
        seen.append((step(context, student), teacher.Act(observation["vector"])[0], action,
                     log_prob))

    system = builder.AddSystem(LiftPolicySystem(
        plant, policy=teacher, pregrasp=pregrasp,
        q_start=plant.GetPositions(plant.CreateDefaultContext()), step_hook=Hook,
        action_override=lambda context, observation: fixed if context.get_time() > 0 else None))
    for name in ("state", "contact_results"):
        builder.Connect(station.GetOutputPort(name), system.GetInputPort(name))
    for name in ("hand.desired_state", "base.desired_state"):
        builder.Connect(system.GetOutputPort(name), station.GetInputPort(name))
    Simulator(builder.Build()).AdvanceTo(0.05)
    assert len(seen) == 3
    for expert_action, teacher_action, _, _ in seen:
        np.testing.assert_allclose(expert_action, teacher_action, atol=1e-6)
    assert np.abs(seen[0][1]).max() > 1e-3  # the teacher's actions are not trivially zero
    assert np.isfinite(seen[0][3]) and not np.allclose(seen[0][2], fixed)  # t = 0: network
    for _, _, action, log_prob in seen[1:]:  # later: the override, the network not run
        np.testing.assert_array_equal(action, fixed)
        assert np.isnan(log_prob)
    with pytest.raises(DaggerError, match="at least one camera"):
        DaggerConfig(cameras=[]).Validate()
    with pytest.raises(DaggerError, match="teacher"):
        TeacherExpert(LiftPolicy(PolicyConfig(variant="student", hidden_sizes=[8])))
    with pytest.raises(DaggerError, match="finger_residual_rad"):
        TeacherExpert(teacher).CheckStudent(PolicyConfig(variant="student",
                                                         finger_residual_rad=0.1))


def test_dagger_aggregates_the_teachers_labels_on_student_driven_states(run):
    rows = _Rows(run)
    assert [int(r["iteration"]) for r in rows] == [0, 1]
    first, second = _Shard(run, 0), _Shard(run, 1)
    assert len(first) == len(second) == 2 * STEPS
    assert [int(r["new_samples"]) for r in rows] == [len(first), len(second)]
    assert [int(r["dataset_size"]) for r in rows] == [len(first), len(first) + len(second)]
    assert first.points.shape == (2 * STEPS, 32, 3) and np.abs(first.points).max() > 0
    assert first.observations.shape[1] == PolicyConfig(variant="student").observation_size
    assert not first.student_acted.any() and second.student_acted.all()
    assert [float(r["beta"]) for r in rows] == [1.0, 0.0]
    assert rows[1]["student_episodes"] == "2" and rows[0]["student_success_rate"] == ""
    # The commands applied follow the actor of each iteration: the base targets in the next
    # step's last_action moved by dt * speed * clip(action).
    offset = 0
    for name, n in ObservationLayout("student", 2):
        if name == "last_action":
            break
        offset += n
    speeds = 0.02 * np.array([0.2, 0.2, 0.2, 0.5, 0.5, 0.5])
    student_0 = LoadPolicyCheckpoint(run / "iterations" / "0000")
    with torch.no_grad():
        student_actions = student_0.actor(student_0.Features(
            torch.as_tensor(second.observations), torch.as_tensor(second.points))).numpy()
    for samples, applied in ((first, first.expert_actions), (second, student_actions)):
        for episode in np.unique(samples.episode):
            k = np.flatnonzero(samples.episode == episode)
            base = samples.observations[k, offset + 18:offset + 24]
            np.testing.assert_allclose(np.diff(base, axis=0),
                                       speeds * np.clip(applied[k[:-1], 18:], -1, 1), atol=1e-6)
    assert not np.allclose(student_actions, second.expert_actions, atol=1e-3)


def test_fitting_lowers_the_students_error_on_held_out_episodes():
    teacher = _Teacher()
    config = _Config(teacher, episode_s=0.2, epochs=60)
    pregrasp = LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER]
    torch.manual_seed(1)
    student = LiftPolicy(config.student)
    tasks = [DaggerEpisodeTask(pregrasp=pregrasp, perturbation_seed=seed, beta=1.0, seed=seed,
                               episode=seed) for seed in range(3)]
    episodes = [RunEpisode(task, student=student, expert=TeacherExpert(teacher), config=config)
                for task in tasks]
    train = Samples.Concatenate([e.samples for e in episodes[:2]])
    held_out = episodes[2].samples
    before = ActionError(student, held_out)
    FitStudent(student, train, config=config, seed=0)
    after = ActionError(student, held_out)
    print(f"held-out action MSE {before:.3g} before fitting, {after:.3g} after")
    assert after < 0.3 * before, (before, after)


def test_checkpoints_are_students_and_resuming_duplicates_nothing(run, teacher_dir, tmp_path):
    student = LoadPolicyCheckpoint(run / "student")
    assert student.config.variant == "student" and student.config.num_points == 32
    last = LoadPolicyCheckpoint(run / "iterations" / "0001").state_dict()
    for key, value in student.state_dict().items():
        torch.testing.assert_close(value, last[key])
    out = tmp_path / "run"
    shutil.copytree(run, out)
    rows = _Rows(out)
    cli = ["--teacher", str(teacher_dir), "--out", str(out)]
    assert distill_main(cli + ["--iterations", "2"]) == 0  # already done: nothing new
    assert _Rows(out) == rows
    # Interrupted after iteration 1 saved its samples, before it was marked done:
    (out / "state.json").write_text(json.dumps({"iteration": 1}))
    assert distill_main(cli + ["--iterations", "2"]) == 0
    assert [r["dataset_size"] for r in _Rows(out)] == [r["dataset_size"] for r in rows]
    refit = LoadPolicyCheckpoint(out / "student").state_dict()
    for key, value in last.items():  # the same samples and seeds give the same student
        torch.testing.assert_close(refit[key], value)
    assert distill_main(cli + ["--iterations", "3"]) == 0
    grown = _Rows(out)
    assert len(grown) == 3 and len(list((out / "data").glob("*.safetensors"))) == 3
    assert int(grown[2]["dataset_size"]) == int(rows[1]["dataset_size"]) + len(_Shard(out, 2))
    assert json.loads((out / "state.json").read_text()) == {"iteration": 3}


def test_a_residual_teacher_is_distilled_into_a_residual_student_on_its_reference(tmp_path):
    torch.manual_seed(1)
    teacher = LiftPolicy(PolicyConfig(hidden_sizes=[32], residual=True))
    with torch.no_grad():
        teacher.actor[-1].weight.normal_(0.0, 0.05)
    config = _Config(teacher)
    assert config.student.residual
    task = DaggerEpisodeTask(pregrasp=LoadPreGrasps(FIXTURE)[CUBE_AND_CYLINDER],
                             perturbation_seed=0, beta=1.0, seed=0, episode=0)
    student = LiftPolicy(config.student)
    outcome = RunEpisode(task, student=student, expert=TeacherExpert(teacher), config=config)
    assert len(outcome.samples.expert_actions) == STEPS
    assert np.abs(outcome.samples.expert_actions).max() > 1e-3
    assert not outcome.samples.student_acted.any()  # beta 1: the teacher acted throughout


def test_the_cli_reports_bad_input_in_one_line_with_status_2(teacher_dir, tmp_path, capsys):
    assert distill_main(["--teacher", str(tmp_path / "no_teacher"),
                         "--out", str(tmp_path / "run")]) == 2
    assert distill_main(["--teacher", str(teacher_dir), "--out", str(tmp_path / "run"),
                         "--config", str(tmp_path / "missing.yaml")]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and all(line.startswith("distill_policy: error: ") for line in lines)
    assert "missing.yaml" in lines[1]
