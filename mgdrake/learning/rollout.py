"""PPO rollout workers: simulate lift episodes with the current policy, return transitions.

``RolloutWorker.Collect(policy_weights, steps) -> RolloutBatch`` is the whole interface:
weights in (numpy arrays, picklable), transitions out. A worker builds the floating lifting
station for a pre-grasp drawn from its set, runs ``LiftPolicySystem`` with sampled actions
(seeded) and a step hook that records each update's observation, action, log-prob and value
and the Eq. (5) reward of the previous action, and simulates whole episodes until it has
``steps`` transitions (the last episode is finished, so a batch can hold a little more).
Episodes are built by ``systems.lift_episode.BuildEpisode``, the evaluation's own
wiring: a residual policy (``PolicyConfig.residual``) runs on the model-based
``LiftController``, so PPO starts from that controller's lifts rather than from nothing.

``MakeWorkerPool`` runs ``num_workers`` workers: in this process for one, else in a
``worker_pool.SpawnedPool`` (spawned processes, each holding its worker), or, with
``--ray-address``, as Ray actors (``RayWorkerPool``, connected by
``mgdrake.ray_executor.ConnectRay``: "local" starts a Ray instance that listens on 127.0.0.1
only; any other address joins a running cluster). Every pool seeds and
splits the work the same way, so the transitions do not depend on where they ran. Ray is
an optional dependency (``pip install 'mgdrake[ray]'``).
"""

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from pydrake.all import Simulator

from mgdrake.dataset.sources import LoadPreGraspsFrom
from mgdrake.grasp.pregrasp import PreGrasp
from mgdrake.learning.ppo import LiftReward, PpoTrainConfig, RolloutBatch, TrainingError
from mgdrake.lifting.controller_config import POLICY
from mgdrake.lifting.perturbation import Perturbation, SamplePerturbation
from mgdrake.lifting.policy import LiftPolicy, LoadPolicyWeights, PolicyWeights
from mgdrake.ray_executor import ConnectRay
from mgdrake.worker_pool import SpawnedPool
from systems.lift_episode import BuildEpisode, EpisodeTask


class RolloutWorker:
    """Collects PPO transitions (see the module docstring).

    Args:
        config: the training run (policy, reward and rollout settings).
        seed: this worker's seed (pre-grasp draws and action noise).
        pregrasps: the episodes' pre-grasps; default: ``config.rollout.pregrasps``, those
            with ``config.policy.num_objects`` objects.
    """

    def __init__(self, config: PpoTrainConfig, *, seed: int,
                 pregrasps: list[PreGrasp] | None = None):
        torch.set_num_threads(1)
        self._config = config
        if pregrasps is None:
            pregrasps = [p for p in LoadPreGraspsFrom(Path(config.rollout.pregrasps))
                         if len(p.scene.objects) == config.policy.num_objects]
        if not pregrasps:
            raise TrainingError(f"no pre-grasp with {config.policy.num_objects} objects in "
                                f"{config.rollout.pregrasps}")
        if config.rollout.hand != "floating":
            raise TrainingError("rollouts support the floating hand only (the paper's "
                                "protocol); the arm needs an IK start per pre-grasp")
        updates = round(config.rollout.episode_s * config.policy.rate_hz)
        if updates % config.policy.hold_updates:
            # Else the episode's last held action would end unrewarded.
            raise TrainingError(f"rollout.episode_s ({config.rollout.episode_s} s) must be a "
                                f"whole number of policy.action_hold_s "
                                f"({config.policy.action_hold_s} s)")
        self._pregrasps = pregrasps
        self._rng = np.random.default_rng(seed)
        self._policy = LiftPolicy(config.policy)

    def Collect(self, policy_weights: dict[str, np.ndarray], steps: int, *,
                seed: int | None = None, imprecise_fraction: float = 0.0) -> RolloutBatch:
        """At least ``steps`` transitions from whole episodes, with these weights.

        Args:
            policy_weights: ``PolicyWeights(policy)``.
            steps: the fewest transitions to return.
            seed: reseeds the worker first (the pool passes one per iteration and worker,
                so a resumed run draws what an uninterrupted one would).
            imprecise_fraction: each episode's chance of an imprecise start (``DrawEpisode``).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        LoadPolicyWeights(self._policy, policy_weights)
        batches, total = [], 0
        while total < steps:
            pregrasp, perturbation, imprecise = self.DrawEpisode(imprecise_fraction)
            batch = self.Episode(pregrasp, seed=int(self._rng.integers(2 ** 31)),
                                 perturbation=perturbation)
            batch.episode_imprecise = [imprecise]
            batches.append(batch)
            total += len(batch)
        return RolloutBatch.Concatenate(batches)

    def DrawEpisode(self, imprecise_fraction: float
                    ) -> tuple[PreGrasp, Perturbation | None, bool]:
        """(pre-grasp, perturbation, imprecise) of the next episode, from the worker's rng.

        The pre-grasp is drawn uniformly; with probability ``imprecise_fraction`` its
        objects are moved (``config.curriculum.imprecise``), else it starts as synthesised
        (perturbation None).
        """
        pregrasp = self._pregrasps[self._rng.integers(len(self._pregrasps))]
        if self._rng.uniform() >= imprecise_fraction:
            return pregrasp, None, False
        perturbation = SamplePerturbation(self._config.curriculum.imprecise,
                                          len(pregrasp.scene.objects),
                                          seed=int(self._rng.integers(2 ** 31)))
        return pregrasp, perturbation, True

    def Episode(self, pregrasp: PreGrasp, *, seed: int | None,
                perturbation: Perturbation | None = None) -> RolloutBatch:
        """One episode from ``pregrasp``: actions sampled with ``seed``, or (None) the mean.

        The episode is ``BuildEpisode``'s ``policy`` controller with this worker's network:
        with ``PolicyConfig.residual`` the policy corrects the model-based
        ``LiftController`` (``RolloutConfig.controller``, run as ``model_based``).

        Args:
            pregrasp: the episode's pre-grasp (its object poses are the policy's goals).
            seed: the action noise's seed; None: the mean action.
            perturbation: moves the objects away from the pre-grasp (and sets friction and
                mass); default: none.
        """
        config = self._config
        n = len(pregrasp.scene.objects)
        task = EpisodeTask(pregrasp=pregrasp, perturbation=perturbation or
                           Perturbation.Identity(n), hand=config.rollout.hand,
                           controller=replace(config.rollout.controller, controller=POLICY))
        records = []  # (observation vector, action, log_prob, value, reward, heights)

        def Record(plant_context, observation, action, log_prob, value):
            heights = np.array([plant.EvalBodyPoseInWorld(plant_context, plant.get_body(i))
                                .translation()[2] for i in bodies]) - z_start
            reward, _ = LiftReward(heights=heights, observation=observation,
                                   config=config.reward)
            records.append((observation["vector"], action, log_prob, value, reward, heights))

        episode = BuildEpisode(task, policy=self._policy, policy_seed=seed, step_hook=Record)
        plant, context = episode.plant, episode.context
        plant_context = plant.GetMyContextFromRoot(context)
        # Body indices, not bodies: the policy system holds this hook (see
        # ``mgdrake.lifting.contacts.HandActuation.actuators``).
        bodies = [plant.GetBodyByName(name).index() for name in pregrasp.scene.InstanceNames()]
        z_start = np.array([plant.EvalBodyPoseInWorld(plant_context, plant.get_body(i))
                            .translation()[2] for i in bodies])
        simulator = Simulator(episode.diagram, context)
        # Updates at 0, dt, ..., episode_s: the one at episode_s rewards the last action.
        simulator.AdvanceTo(config.rollout.episode_s)
        simulator.AdvancePendingEvents()
        return _Transitions(records, success_height=config.reward.success_height_m)


def _Transitions(records: list, *, success_height: float) -> RolloutBatch:
    # Update k's record holds the reward of action k-1: T updates give T-1 transitions.
    if len(records) < 2:
        raise TrainingError("an episode needs at least two policy updates; lengthen "
                            "rollout.episode_s")
    obs, actions, log_probs, values, rewards, heights = zip(*records)
    n = len(records) - 1
    ends = np.zeros(n, bool)
    ends[-1] = True
    returns = float(np.sum(rewards[1:]))
    return RolloutBatch(
        observations=np.array(obs[:n]), actions=np.array(actions[:n]),
        log_probs=np.array(log_probs[:n]), values=np.array(values[:n]),
        next_values=np.array(values[1:]), rewards=np.array(rewards[1:]), episode_ends=ends,
        episode_returns=[returns],
        episode_successes=[bool(np.all(heights[-1] >= success_height))],
        episode_min_heights=[float(np.min(heights[-1]))])


_WORKER: RolloutWorker | None = None


def _StartWorker(config: PpoTrainConfig, seed: int) -> None:
    global _WORKER
    _WORKER = RolloutWorker(config, seed=seed)


def _Collect(weights: dict[str, np.ndarray], steps: int, seed: int,
             imprecise_fraction: float) -> RolloutBatch:
    return _WORKER.Collect(weights, steps, seed=seed, imprecise_fraction=imprecise_fraction)


class WorkerPool:
    """``num_workers`` rollout workers; ``Collect`` splits the steps between them.

    Args:
        config: the training run (``num_workers``, ``seed``).
    """

    def __init__(self, config: PpoTrainConfig):
        self._config = config
        self._executors = []
        self._local = None
        if config.num_workers == 1:
            self._local = RolloutWorker(config, seed=_WorkerSeed(config, 0))
        else:
            # One single-process executor per worker, so each keeps its own seeded worker.
            self._executors = [SpawnedPool(
                max_workers=1, initializer=_StartWorker,
                initargs=(config, _WorkerSeed(config, i)))
                for i in range(config.num_workers)]

    def Collect(self, policy: LiftPolicy, *, steps: int, iteration: int,
                imprecise_fraction: float = 0.0) -> RolloutBatch:
        """Transitions from every worker with ``policy``'s current weights.

        Args:
            policy: the learner's policy.
            steps: the fewest transitions in all.
            iteration: the 0-based iteration (seeds this iteration's draws).
            imprecise_fraction: each episode's chance of an imprecise start (the curriculum).
        """
        weights = PolicyWeights(policy)
        seed = (self._config.seed * 1_000_003 + iteration) * 1009
        if self._local is not None:
            return self._local.Collect(weights, steps, seed=seed,
                                       imprecise_fraction=imprecise_fraction)
        share = -(-steps // self._config.num_workers)
        return RolloutBatch.Concatenate(self._Run(weights, share, seed, imprecise_fraction))

    def _Run(self, weights: dict[str, np.ndarray], share: int, seed: int,
             imprecise_fraction: float) -> list[RolloutBatch]:
        """Worker i collects ``share`` steps with seed ``seed + i``; their batches in order."""
        futures = [e.submit(_Collect, weights, share, seed + i, imprecise_fraction)
                   for i, e in enumerate(self._executors)]
        return [f.result() for f in futures]

    def __enter__(self) -> "WorkerPool":
        return self

    def __exit__(self, *exc) -> None:
        for executor in self._executors:
            executor.shutdown(cancel_futures=True)


def _WorkerSeed(config: PpoTrainConfig, index: int) -> int:
    return config.seed * 1000 + 1 + index


class RayWorkerPool(WorkerPool):
    """``num_workers`` ``RolloutWorker``s as Ray actors (one CPU each), same interface.

    Worker i is seeded and given steps exactly as ``WorkerPool``'s process i, so a run
    collects the same transitions with either pool.

    Args:
        config: the training run (``num_workers``, ``seed``).
        address: "local": start a Ray instance in this process (``num_workers`` CPUs, no
            dashboard, listening on 127.0.0.1 only) and stop it on exit; else a running
            cluster's address for ``ray.init`` (e.g. "auto" or "ray://head:10001"). An
            already initialised Ray is used as it is.
    """

    def __init__(self, config: PpoTrainConfig, *, address: str):
        self._config = config
        self._local = None  # even one worker is an actor: WorkerPool.Collect calls _Run
        self._executors = []
        self._ray, self._started = ConnectRay(address, num_cpus=config.num_workers)
        actor = self._ray.remote(num_cpus=1)(RolloutWorker)
        self._actors = [actor.remote(config, seed=_WorkerSeed(config, i))
                        for i in range(config.num_workers)]

    def _Run(self, weights: dict[str, np.ndarray], share: int, seed: int,
             imprecise_fraction: float) -> list[RolloutBatch]:
        weights = self._ray.put(weights)  # sent once, shared by every actor
        return self._ray.get([actor.Collect.remote(weights, share, seed=seed + i,
                                                   imprecise_fraction=imprecise_fraction)
                              for i, actor in enumerate(self._actors)])

    def __exit__(self, *exc) -> None:
        for actor in self._actors:
            self._ray.kill(actor)
        if self._started:
            self._ray.shutdown()


def MakeWorkerPool(*, config: PpoTrainConfig, ray_address: str | None = None) -> WorkerPool:
    """The local pool, or (with ``ray_address``) a ``RayWorkerPool``.

    Raises:
        ExecutorError: ``ray_address`` was given but ray is not installed or unreachable.
    """
    if ray_address:
        return RayWorkerPool(config, address=ray_address)
    return WorkerPool(config)


def EvaluatePolicy(policy: LiftPolicy, *, config: PpoTrainConfig) -> dict:
    """Deterministic (mean-action) episodes from every matching pre-grasp of the rollout set.

    Success is Eq. (5)'s: every object at least ``reward.success_height_m`` above its start
    at the episode's end, with identity perturbations (no pose noise, registry friction).

    Returns:
        ``episodes``, ``success_rate``, ``mean_return`` and per-episode
        ``min_heights_m``.
    """
    worker = RolloutWorker(config, seed=config.seed)
    worker._policy = policy.eval()
    batches = [worker.Episode(pregrasp, seed=None) for pregrasp in worker._pregrasps]
    batch = RolloutBatch.Concatenate(batches)
    return {"episodes": len(batches),
            "success_rate": float(np.mean(batch.episode_successes)),
            "mean_return": float(np.mean(batch.episode_returns)),
            "min_heights_m": [round(h, 4) for h in batch.episode_min_heights]}
