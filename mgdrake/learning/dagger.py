"""DAgger (paper Sec. III-B/III-C): distils a state-based expert into the vision-based student.

Each iteration i runs ``episodes_per_iteration`` lift episodes in the floating lifting station
with its RGB-D cameras, where the acting policy is DAgger's mixture: at every control step
the expert acts with probability beta_i = ``beta_decay`` ** i, else the student does
(``beta_decay`` 0, the default: the expert drives iteration 0, the student every later one).
At every step, whoever acts, the episode records the student's inputs (the student
observation vector and the fused camera cloud in the palm frame, subsampled to
``PolicyConfig.num_points`` exactly as ``LiftPolicySystem`` feeds it) and the expert's action
for that same state. The samples are aggregated with those of all earlier iterations and the
student is fitted by supervised regression: the MSE between its mean action and the expert's
action clipped to [-1, 1] (``LiftPolicySystem`` clips before applying, so larger values
command the same thing).

The expert is any ``Expert``: a callable ``expert(plant, pregrasp)`` returning, per episode,
a step function ``step(plant_context, observation) -> action (24,)`` (``observation`` is the
student's ``ObservationBuilder.Compute`` dict). ``TeacherExpert`` is the state-based teacher
(a teacher-variant ``LiftPolicy``'s mean action on the teacher observation, which it completes
from the student's with the object rows read from the plant's state); a model-based
controller can be wrapped the same way later.

Output directory (re-running ``RunDagger`` on it resumes from the last completed iteration;
a crash after an iteration's samples were saved reuses them, so no data is duplicated; every
file is written by ``mgdrake.run_dir``)::

    DIR/dagger_config.yaml            the run's DaggerConfig
    DIR/data/iteration_NNNN.safetensors   that iteration's samples (observations, points,
                                      expert_actions, student_acted, episode)
    DIR/student/                      the latest student (SavePolicyCheckpoint, variant student)
    DIR/iterations/NNNN/              the student after iteration NNNN
    DIR/log.csv                       one row per iteration (LOG_FIELDS)
    DIR/state.json                    {"iteration": completed iterations}

Everything is seeded: episode i of iteration k draws its pre-grasp, perturbation and
mixing coin flips from (seed, k, i) alone, so the data do not depend on ``num_workers``.
"""

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
from pydrake.all import CameraConfig, Context, MultibodyPlant, Simulator
from pydrake.common.yaml import yaml_dump_typed
from safetensors.numpy import save

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.errors import MgdrakeError
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.lifting.controller_config import LiftControllerConfig
from mgdrake.lifting.observations import (
    ObservationBuilder,
    ObservationGoals,
    ObservationLayout,
)
from mgdrake.lifting.perturbation import PerturbationConfig, SamplePerturbation
from mgdrake.lifting.point_cloud import PointCloudConfig
from mgdrake.lifting.policy import (
    LiftPolicy,
    LoadPolicyCheckpoint,
    LoadPolicyWeights,
    PolicyConfig,
    PolicyWeights,
    SavePolicyCheckpoint,
)
from mgdrake.run_dir import LOG_NAME, AtomicWrite, CsvLog, ReadState, WriteState
from mgdrake.tensor_files import ReadTensorFile
from mgdrake.typed_yaml import LoadTypedYaml
from mgdrake.worker_pool import SpawnedPool
from systems.lift_episode import BuildLiftEpisode
from systems.lift_policy import SubsamplePoints
from systems.lifting_station import LiftingStationConfig, LoadLiftingStationConfig
from systems.success_monitor import SUCCESS_HEIGHT

CONFIG_NAME = "dagger_config.yaml"
STUDENT_DIR = "student"
LOG_FIELDS = ("iteration", "beta", "episodes", "new_samples", "dataset_size",
              "latest_action_mse", "train_action_mse", "success_rate", "student_episodes",
              "student_success_rate", "collect_s", "fit_s")
# The action-mapping fields a student must share with the teacher whose actions it copies.
ACTION_MAPPING = ("num_objects", "finger_residual_rad", "base_linear_speed_mps",
                  "base_angular_speed_radps", "rate_hz", "residual")
SHARD_FORMAT = "mgdrake.dagger_samples/1"

# expert(plant, pregrasp) -> step(plant_context, student observation dict) -> action (24,)
ExpertStep = Callable[[Context, dict], np.ndarray]
Expert = Callable[[MultibodyPlant, PreGrasp], ExpertStep]


class DaggerError(MgdrakeError, ValueError):
    """A DAgger configuration, expert or output directory is invalid."""


def _WithCameras() -> LiftingStationConfig:
    return LoadLiftingStationConfig("WithCameras")


@dataclass
class DaggerConfig:
    """A DAgger run; loads from YAML (``pydrake.common.yaml.yaml_load_typed``).

    Attributes:
        student: the student network (variant "student"; its action mapping must match the
            teacher's, see ``ACTION_MAPPING``).
        pregrasps: the pre-grasp YAML or Grasp'Em dataset directory the episodes start
            from (those with ``student.num_objects`` objects are used).
        iterations: DAgger iterations in total.
        episodes_per_iteration: episodes collected per iteration.
        episode_s: simulated seconds per episode; None: ``student.episode_s`` or the
            controller timeline (1.8 s) [s].
        beta_decay: beta_i = beta_decay ** i, the chance that the expert acts at a step of
            iteration i (0: the expert in iteration 0 only, DAgger's usual choice).
        epochs: passes over the aggregated data per iteration.
        batch_size: samples per gradient step.
        learning_rate: Adam's step size (a fresh Adam each iteration).
        perturbation: per-episode object pose noise, friction and mass (seeded).
        cameras: the station's RGB-D cameras (default: ``WithCameras``'s three at 160x120);
            fewer or smaller cameras are cheaper but see less.
        point_cloud: how the depth images become the fused cloud.
        success_height_m: every object must rise this much for a successful episode [m].
        seed: seeds the student's initialisation, the episodes and the minibatches.
        num_workers: episode worker processes (1: in this process).
    """

    student: PolicyConfig = field(default_factory=lambda: PolicyConfig(variant="student"))
    pregrasps: str = "tests/data/pregrasps_small.yaml"
    iterations: int = 10
    episodes_per_iteration: int = 8
    episode_s: float | None = None
    beta_decay: float = 0.0
    epochs: int = 20
    batch_size: int = 256
    learning_rate: float = 1e-3
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    cameras: list[CameraConfig] = field(default_factory=lambda: _WithCameras().cameras)
    point_cloud: PointCloudConfig = field(default_factory=lambda: _WithCameras().point_cloud)
    success_height_m: float = SUCCESS_HEIGHT
    seed: int = 0
    num_workers: int = 1

    @property
    def duration_s(self) -> float:
        """Simulated seconds per episode."""
        return (self.episode_s or self.student.episode_s
                or LiftControllerConfig().duration_s)

    def Validate(self) -> "DaggerConfig":
        """Checks the values; returns self.

        Raises:
            DaggerError: a non-student network, no cameras, or a non-positive count.
        """
        self.student.Validate()
        if self.student.variant != "student":
            raise DaggerError(f"DAgger trains the vision student: set student.variant to "
                              f"'student', not '{self.student.variant}'")
        if not self.cameras:
            raise DaggerError("the student sees the station's fused camera cloud: give at "
                              "least one camera (the default is WithCameras' three)")
        if min(self.iterations, self.episodes_per_iteration, self.epochs, self.batch_size,
               self.num_workers) < 1 or self.learning_rate <= 0 or self.duration_s <= 0:
            raise DaggerError("iterations, episodes_per_iteration, epochs, batch_size, "
                              "num_workers, learning_rate and the episode length must be "
                              "positive")
        if not 0.0 <= self.beta_decay <= 1.0:
            raise DaggerError(f"beta_decay must be in [0, 1], got {self.beta_decay}")
        return self

    def Beta(self, iteration: int) -> float:
        """The expert's share of the steps in ``iteration`` (1 in iteration 0)."""
        return float(self.beta_decay ** iteration)

    def to_yaml(self) -> str:
        """This config as YAML."""
        return yaml_dump_typed(self)

    @staticmethod
    def from_yaml(text: str) -> "DaggerConfig":
        """Parses (and validates) a config written by ``to_yaml``."""
        return LoadTypedYaml(DaggerConfig, text, error=DaggerError,
                             what="DaggerConfig").Validate()


def StudentConfigFor(teacher: PolicyConfig, **kwargs) -> PolicyConfig:
    """A student config with the teacher's action mapping; ``kwargs`` set the rest."""
    values = {f.name: getattr(teacher, f.name) for f in fields(PolicyConfig)
              if f.name in ACTION_MAPPING + ("episode_s",)}
    return PolicyConfig(**{**values, **kwargs, "variant": "student"}).Validate()


class TeacherExpert:
    """The state-based teacher as an ``Expert``: its mean action on the teacher observation.

    Args:
        policy: a teacher-variant ``LiftPolicy`` (e.g. ``LoadPolicyCheckpoint(dir)``).

    Raises:
        DaggerError: the policy is not a teacher.
    """

    def __init__(self, policy: LiftPolicy):
        if policy.config.variant != "teacher":
            raise DaggerError(f"the DAgger expert must be a teacher policy, got variant "
                              f"'{policy.config.variant}'")
        self.policy = policy.eval()

    def CheckStudent(self, student: PolicyConfig) -> None:
        """Raises DaggerError unless ``student`` maps actions as the teacher does."""
        different = [name for name in ACTION_MAPPING
                     if getattr(student, name) != getattr(self.policy.config, name)]
        if different:
            raise DaggerError(f"the student's {', '.join(different)} differ from the "
                              f"teacher's, so the teacher's actions would mean other commands; "
                              f"build the student config with StudentConfigFor(teacher)")

    def __call__(self, plant: MultibodyPlant, pregrasp: PreGrasp) -> ExpertStep:
        builder = ObservationBuilder(plant, object_names=pregrasp.scene.InstanceNames(),
                                     goals=ObservationGoals.FromPreGrasp(pregrasp),
                                     variant="teacher")
        student_layout = ObservationLayout("student", self.policy.config.num_objects)
        if builder.layout[:len(student_layout)] != student_layout:
            raise DaggerError("the student observation is not the teacher's prefix")

        def Step(plant_context: Context, observation: dict) -> np.ndarray:
            entries = {**observation, **builder.ObjectEntries(plant_context)}
            vector = np.concatenate([np.ravel(entries[name]) for name, _ in builder.layout])
            return self.policy.Act(vector)[0]

        return Step


@dataclass
class Samples:
    """DAgger samples, in time order within each episode.

    Attributes:
        observations: (T, n) student observation vectors.
        points: (T, num_points, 3) scene points in the palm frame, as the student saw them [m].
        expert_actions: (T, 24) the expert's action for each state (unclipped).
        student_acted: (T,) whether the student (not the expert) chose the applied action.
        episode: (T,) the episode's id (iteration * 100000 + index in the iteration).
    """

    observations: np.ndarray
    points: np.ndarray
    expert_actions: np.ndarray
    student_acted: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.observations)

    @staticmethod
    def Concatenate(parts: list["Samples"]) -> "Samples":
        return Samples(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                          for f in fields(Samples)})

    def Save(self, path: Path, *, metadata: dict[str, str]) -> None:
        """Writes a safetensors shard atomically."""
        AtomicWrite(path, save({f.name: np.ascontiguousarray(getattr(self, f.name))
                                for f in fields(Samples)},
                               metadata={"format": SHARD_FORMAT, **metadata}))

    @staticmethod
    def Load(path: Path) -> tuple["Samples", dict[str, str]]:
        """(samples, header metadata) of a shard written by ``Save``."""
        tensors, header = ReadTensorFile(path)
        if header.get("format") != SHARD_FORMAT:
            raise DaggerError(f"{path} is not a DAgger shard (format {header.get('format')!r})")
        return Samples(**{f.name: tensors[f.name].numpy() for f in fields(Samples)}), header


@dataclass
class DaggerEpisodeTask:
    """One DAgger episode.

    Attributes:
        pregrasp: where it starts.
        perturbation_seed: seeds its object pose noise, friction and mass.
        beta: the chance that the expert acts at each step.
        seed: seeds the mixing coin flips.
        episode: its id (``Samples.episode``).
    """

    pregrasp: PreGrasp
    perturbation_seed: int
    beta: float
    seed: int
    episode: int


@dataclass
class EpisodeOutcome:
    """An episode's samples and whether every object rose ``success_height_m``."""

    samples: Samples
    success: bool
    student_only: bool


def RunEpisode(task: DaggerEpisodeTask, *, student: LiftPolicy, expert: Expert,
               config: DaggerConfig) -> EpisodeOutcome:
    """Simulates one mixture-policy episode with the cameras and records its samples.

    Args:
        task: the episode.
        student: the student (acts at the steps the expert does not).
        expert: labels every step (and acts with probability ``task.beta``).
        config: cameras, point cloud, episode length, perturbations.
    """
    pregrasp = task.pregrasp
    perturbation = SamplePerturbation(config.perturbation, len(pregrasp.scene.objects),
                                      seed=task.perturbation_seed)
    coins = np.random.default_rng(task.seed)
    current = {}
    records = []
    expert_step = []  # set once the episode's plant exists

    def Override(plant_context: Context, observation: dict) -> np.ndarray | None:
        current["label"] = np.asarray(expert_step[0](plant_context, observation), float)
        current["expert"] = task.beta >= 1.0 or (task.beta > 0.0
                                                 and coins.random() < task.beta)
        return current["label"] if current["expert"] else None

    def Record(plant_context, observation, action, log_prob, value) -> None:
        records.append((observation["vector"],
                        SubsamplePoints(observation["points"], student.config.num_points),
                        current["label"], not current["expert"]))

    # A residual student gets the model-based reference controller, as its teacher had.
    episode = BuildLiftEpisode(
        pregrasp=pregrasp, hand="floating", controller=LiftControllerConfig(),
        perturbation=perturbation, policy=student, step_hook=Record, action_override=Override,
        station_config=LiftingStationConfig(cameras=config.cameras,
                                            point_cloud=config.point_cloud,
                                            success_height=config.success_height_m))
    expert_step.append(expert(episode.plant, pregrasp))
    Simulator(episode.diagram, episode.context).AdvanceTo(config.duration_s)
    success = bool(episode.diagram.GetOutputPort("success").Eval(episode.context)[0])
    obs, points, labels, acted = zip(*records)
    samples = Samples(observations=np.array(obs, np.float64),
                      points=np.array(points, np.float32),
                      expert_actions=np.array(labels, np.float32),
                      student_acted=np.array(acted, bool),
                      episode=np.full(len(records), task.episode, np.int64))
    return EpisodeOutcome(samples, success, bool(np.all(samples.student_acted)))


def IterationTasks(config: DaggerConfig, pregrasps: list[PreGrasp], *,
                   iteration: int) -> list[DaggerEpisodeTask]:
    """The episodes of ``iteration``: a pure function of the seed and the iteration."""
    tasks = []
    for i in range(config.episodes_per_iteration):
        rng = np.random.default_rng([config.seed, iteration, i])
        tasks.append(DaggerEpisodeTask(pregrasp=pregrasps[int(rng.integers(len(pregrasps)))],
                                 perturbation_seed=int(rng.integers(2 ** 31)),
                                 beta=config.Beta(iteration), seed=int(rng.integers(2 ** 31)),
                                 episode=iteration * 100000 + i))
    return tasks


def _Clipped(actions) -> torch.Tensor:
    return torch.clamp(torch.as_tensor(actions, dtype=torch.float32), -1.0, 1.0)


@torch.no_grad()
def ActionError(student: LiftPolicy, samples: Samples, *, batch_size: int = 1024) -> float:
    """Mean squared error of the student's mean action against the clipped expert action."""
    if len(samples) == 0:
        return float("nan")
    total = 0.0
    for start in range(0, len(samples), batch_size):
        end = start + batch_size
        mean = student.actor(student.Features(torch.as_tensor(samples.observations[start:end]),
                                              torch.as_tensor(samples.points[start:end])))
        total += float(((mean - _Clipped(samples.expert_actions[start:end])) ** 2).sum())
    return total / (len(samples) * samples.expert_actions.shape[1])


def FitStudent(student: LiftPolicy, samples: Samples, *, config: DaggerConfig,
               seed: int) -> float:
    """Regresses the student's mean action on the expert's; returns the final training MSE.

    The observation normaliser is first reset to the statistics of ``samples``; a fresh Adam
    runs ``config.epochs`` shuffled passes (the shuffles seeded with ``seed``).
    """
    with torch.no_grad():
        student.obs_mean.zero_()
        student.obs_var.fill_(1.0)
        student.obs_count.fill_(1e-4)
    student.UpdateNormalizer(samples.observations)
    parameters = [p for name, p in student.named_parameters()
                  if name.startswith(("actor.", "point_net."))]
    optimizer = torch.optim.Adam(parameters, lr=config.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    obs = torch.as_tensor(samples.observations)
    points = torch.as_tensor(samples.points)
    targets = _Clipped(samples.expert_actions)
    student.train()
    for _ in range(config.epochs):
        order = torch.randperm(len(samples), generator=generator)
        for start in range(0, len(samples), config.batch_size):
            batch = order[start:start + config.batch_size]
            mean = student.actor(student.Features(obs[batch], points[batch]))
            loss = torch.mean((mean - targets[batch]) ** 2)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    student.eval()
    return ActionError(student, samples)


_WORKER: tuple | None = None


def _StartWorker(config_yaml: str, expert: Expert) -> None:
    global _WORKER
    torch.set_num_threads(1)
    config = DaggerConfig.from_yaml(config_yaml)  # as YAML: CameraConfig does not pickle
    _WORKER = (config, expert, LiftPolicy(config.student))


def _RunTask(task: DaggerEpisodeTask, weights: dict[str, np.ndarray]) -> EpisodeOutcome:
    config, expert, student = _WORKER
    LoadPolicyWeights(student, weights)
    return RunEpisode(task, student=student, expert=expert, config=config)


class EpisodePool:
    """Runs episode tasks in this process (one worker) or in spawned worker processes.

    Args:
        config: the run (``num_workers``).
        expert: picklable when ``num_workers`` > 1 (``TeacherExpert`` is).
    """

    def __init__(self, config: DaggerConfig, expert: Expert):
        self._executor = None
        if config.num_workers == 1:
            _StartWorker(config.to_yaml(), expert)
        else:
            self._executor = SpawnedPool(
                max_workers=config.num_workers, initializer=_StartWorker,
                initargs=(config.to_yaml(), expert))

    def Run(self, tasks: list[DaggerEpisodeTask], student: LiftPolicy) -> list[EpisodeOutcome]:
        """The tasks' outcomes, in task order, with ``student``'s current weights."""
        weights = PolicyWeights(student)
        if self._executor is None:
            return [_RunTask(task, weights) for task in tasks]
        return list(self._executor.map(_RunTask, tasks, [weights] * len(tasks)))

    def __enter__(self) -> "EpisodePool":
        return self

    def __exit__(self, *exc) -> None:
        if self._executor is not None:
            self._executor.shutdown(cancel_futures=True)


def _ShardPath(out_dir: Path, iteration: int) -> Path:
    return out_dir / "data" / f"iteration_{iteration:04d}.safetensors"


def _StartOrResume(config: DaggerConfig, out_dir: Path) -> tuple[DaggerConfig, int]:
    """(the run's config, completed iterations); writes the config of a new run."""
    saved = out_dir / CONFIG_NAME
    if saved.is_file():
        resumed = DaggerConfig.from_yaml(saved.read_text())
        resumed.iterations = config.iterations
        resumed.num_workers = config.num_workers
        try:
            completed = int((ReadState(out_dir) or {"iteration": 0})["iteration"])
        except (KeyError, TypeError, ValueError) as e:
            raise DaggerError(f"cannot resume from {out_dir}: {e}; delete it to start "
                              f"over") from e
        return resumed.Validate(), completed
    (out_dir / "data").mkdir(parents=True, exist_ok=True)
    AtomicWrite(saved, config.to_yaml())
    return config, 0


def RunDagger(*, config: DaggerConfig, expert: Expert, out_dir: Path,
              log: Callable[[str], None] = print) -> LiftPolicy:
    """Runs (or resumes) DAgger; see the module docstring. Returns the latest student.

    Args:
        config: the run; on resume the saved config is used, except ``iterations`` and
            ``num_workers``.
        expert: labels every step and acts in iteration 0 (``TeacherExpert(teacher)``).
        out_dir: the output directory (created; resumed when it holds a run).
        log: receives one progress line per iteration.

    Raises:
        DaggerError: the config is invalid, the student does not match the teacher, or no
            pre-grasp has ``student.num_objects`` objects.
    """
    out_dir = Path(out_dir)
    config, completed = _StartOrResume(config.Validate(), out_dir)
    if isinstance(expert, TeacherExpert):
        expert.CheckStudent(config.student)
    pregrasps = [p for p in LoadPreGraspsFrom(Path(config.pregrasps))
                 if len(p.scene.objects) == config.student.num_objects]
    if not pregrasps:
        raise DaggerError(f"no pre-grasp with {config.student.num_objects} objects in "
                          f"{config.pregrasps}")
    if completed:  # the student that ended the last completed iteration
        student = LoadPolicyCheckpoint(out_dir / "iterations" / f"{completed - 1:04d}")
    else:
        torch.manual_seed(config.seed)
        student = LiftPolicy(config.student)
    parts = [Samples.Load(_ShardPath(out_dir, i))[0] for i in range(completed)]
    # Rows logged after the last completed iteration (before a crash) are logged again.
    run_log = CsvLog(out_dir / LOG_NAME, LOG_FIELDS,
                     keep=lambda row: int(row["iteration"]) < completed)
    with EpisodePool(config, expert) as pool:
        for iteration in range(completed, config.iterations):
            start = time.perf_counter()
            shard = _ShardPath(out_dir, iteration)
            if shard.is_file():  # collected before an interruption: reuse, never duplicate
                new, header = Samples.Load(shard)
                successes = json.loads(header["successes"])
                student_only = json.loads(header["student_only"])
            else:
                outcomes = pool.Run(IterationTasks(config, pregrasps, iteration=iteration),
                                    student)
                new = Samples.Concatenate([o.samples for o in outcomes])
                successes = [o.success for o in outcomes]
                student_only = [o.student_only for o in outcomes]
                new.Save(shard, metadata={"successes": json.dumps(successes),
                                          "student_only": json.dumps(student_only)})
            collected = time.perf_counter()
            latest_mse = ActionError(student, new)
            parts.append(new)
            data = Samples.Concatenate(parts)
            train_mse = FitStudent(student, data, config=config,
                                   seed=config.seed * 1_000_003 + iteration)
            metadata = {"iteration": str(iteration), "dataset_size": str(len(data))}
            SavePolicyCheckpoint(out_dir / "iterations" / f"{iteration:04d}", policy=student,
                                 metadata=metadata)
            SavePolicyCheckpoint(out_dir / STUDENT_DIR, policy=student, metadata=metadata)
            solo = [s for s, only in zip(successes, student_only) if only]
            row = {"iteration": iteration, "beta": config.Beta(iteration),
                   "episodes": len(successes), "new_samples": len(new),
                   "dataset_size": len(data), "latest_action_mse": f"{latest_mse:.6g}",
                   "train_action_mse": f"{train_mse:.6g}",
                   "success_rate": f"{np.mean(successes):.4g}",
                   "student_episodes": len(solo),
                   "student_success_rate": f"{np.mean(solo):.4g}" if solo else "",
                   "collect_s": f"{collected - start:.1f}",
                   "fit_s": f"{time.perf_counter() - collected:.1f}"}
            run_log.Append(row)
            WriteState(out_dir, {"iteration": iteration + 1})
            log(f"iteration {iteration + 1}/{config.iterations}: beta {row['beta']:.3g}, "
                f"+{len(new)} samples ({len(data)} in all), action MSE on the new data "
                f"{latest_mse:.4g} -> {train_mse:.4g} (fit, all data), success "
                f"{row['success_rate']} (student alone: {row['student_success_rate'] or '-'}), "
                f"{row['collect_s']} s collect, {row['fit_s']} s fit")
    return student
