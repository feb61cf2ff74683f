"""The pipeline in one function: ``RunPipeline(scenario) -> PipelineReport``.

``PipelineScenario`` (typed YAML) holds everything a run needs: the scene (registry names
or mesh paths, or a random draw), the proposal (sampler, DFC budget, the pre-grasp program,
or saved pre-grasps), the selection (arm trials and proposal rounds), the reach, the lift
(controller, cameras, lift height) and the seed. Named scenarios live in
``mgdrake/pipeline/scenarios.yaml`` (``LoadPipelineScenario("Default")``).

``RunPipeline`` reads like the pipeline::

    scene      = MakePipelineScene(scenario)             # place the objects
    candidates = propose(round)                          # sample, refine, rank, trial lift
    reach      = choose(candidates)                      # reach planning (+ arm trials)
    outcomes   = [simulate(reach, perturbation), ...]    # reach and lift, once per trial

``apps/plan_and_lift.py`` runs it once, unperturbed; the end-to-end evaluation
(``mgdrake.evaluation.end_to_end``) runs it per scene with the lifting protocol's
perturbed trials. A failure that the user can fix or that the scene causes (bad input, no
pre-grasp, no reachable one) is not raised: the report says at which stage it stopped and
why.
"""

import copy
import dataclasses
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.all import Meshcat
from pydrake.common.yaml import yaml_load_typed

from mgdrake.diffusion.sampler import DEFAULT_CHECKPOINT_DIR
from mgdrake.errors import MgdrakeError, ScenarioError
from mgdrake.grasp.pregrasp import LoadPreGrasps, SavePreGrasps
from mgdrake.grasp.provenance import ProcessStamp
from mgdrake.lifting.controller_config import (
    CONTROLLERS,
    OBJECT_POSE_SOURCES,
    LiftControllerConfig,
)
from mgdrake.lifting.perturbation import Perturbation, PerturbationConfig
from mgdrake.objects import ObjectNames
from mgdrake.pipeline.acquire import AcquisitionConfig
from mgdrake.pipeline.export import ExportTrajectory
from mgdrake.pipeline.lift_controllers import (
    PIPELINE_CONTROLLERS,
    ResolveLiftController,
)
from mgdrake.pipeline.propose import (
    SAMPLERS,
    ArmProposalConfig,
    NoPreGraspError,
    ProposePreGrasps,
)
from mgdrake.pipeline.reach import NoReachError, PlanFirstReachable
from mgdrake.pipeline.select import (
    REPORTED_METRICS,
    ProposalClock,
    ProposeAndChoose,
    RoundSeed,
)
from mgdrake.pipeline.simulate import SimulateReachAndLift
from mgdrake.pipeline.user_meshes import IsMeshPath, UserMeshScale
from mgdrake.planning.reach import ReachConfig
from mgdrake.scene import SampleTabletopScene, TabletopScene
from mgdrake.typed_yaml import YAML_ERRORS, NonFiniteProblem

SCENARIOS_FILE = Path(__file__).with_name("scenarios.yaml")
# Report stages, in pipeline order: where a run stopped ("done": it simulated).
STAGES = ("scene", "propose", "reach", "done")
MAX_OBJECTS = 5


@dataclass
class SceneRequest:
    """Which objects, and how they are placed (seeded by ``PipelineScenario.seed``).

    Attributes:
        objects: registry names or mesh paths (``.obj``, ``.stl``, ``.ply``).
        num_objects: instead of ``objects``: this many distinct random training objects.
        scale: the mesh-path objects' scale (None: chosen from the file's size, with a
            warning when it is not 1: millimetres, or too large for the hand; see
            ``mgdrake.pipeline.user_meshes``).
    """

    objects: list[str] = field(default_factory=lambda: ["cube", "cylinder"])
    num_objects: int | None = None
    scale: float | None = None


@dataclass
class ProposalRequest:
    """Where the candidate pre-grasps come from.

    Attributes:
        sampler: one of ``SAMPLERS`` ("dfc", "diffusion", "diffusion+dfc"). The default,
            DFC's chains started from the committed diffusion checkpoint's samples, lifted 83 %
            of the untuned Syn-Pl trials on the arm against 66 % for DFC from random starts
            (benchmarks/RESULTS.md, "DFC warm-started by diffusion, end to end").
        diffusion_checkpoint: the diffusion checkpoint directory ("": the committed one).
        batch_size: DFC chains (one per diffusion sample with "diffusion+dfc").
        steps: DFC Langevin steps (None: the budget for the object count).
        refine_steps: DFC refinement steps (None: the budget for the object count).
        optimize: refine the candidates with the Drake pre-grasp program.
        pregrasps: a saved pre-grasp YAML file to use instead of sampling ("": sample); its
            first scene is the run's scene.
        min_lifting: batches are drawn (up to three a round) until this many candidates
            lift every object in their floating-hand trial lifts
            (``ProposalConfig.min_lifting``).
    """

    sampler: str = "diffusion+dfc"
    diffusion_checkpoint: str = ""
    batch_size: int = 64
    steps: int | None = None
    refine_steps: int | None = None
    optimize: bool = True
    pregrasps: str = ""
    min_lifting: int = 1


@dataclass
class SelectionRequest:
    """How the executed candidate is chosen (``mgdrake.pipeline.select``).

    Attributes:
        arm_trials: reachable candidates tried in simulation (reach and lift, unperturbed);
            the first that lifts every object is executed (0: the first reachable, untried).
            One: on the 20 untuned Syn-Pl scenes the first arm trial lifted in 19, and in
            the twentieth no second or third trial did either, so three trials executed
            the same candidates and lifted the same trials (benchmarks/RESULTS.md, "Syn-Pl
            with the servo-lag lead, and one arm trial"). The main job's trial is its
            execution, reused.
        rounds: with arm trials, proposal batches drawn at most until a candidate lifts
            every object in all its arm trials. One round (up to three batches of
            proposals within it) lifted 88 % of the untuned Syn-Pl trials end to end
            (benchmarks/RESULTS.md, "Reachable pre-grasps that the IK called
            unreachable"); a second round costs a whole proposal again.
        robust_trials: with arm trials, perturbed trials of each candidate that lifts
            unperturbed; candidates are ranked by the share that lift every object.
        finger_opening: how far a finger that backing its contacts off does not clear is
            opened at the end of the reach, at most (0: every finger arrives on the
            pre-grasp's own joints, 1: the flat open hand; ``mgdrake.pipeline.arrival``);
            the lifting controller closes them.
        reach: the reach planner's settings (``mgdrake.planning.reach.ReachConfig``).
    """

    arm_trials: int = 1
    rounds: int = 1
    robust_trials: int = 0
    finger_opening: float = 0.2
    reach: ReachConfig = field(default_factory=ReachConfig)


@dataclass
class LiftRequest:
    """How the objects are lifted.

    Attributes:
        controller: ``PIPELINE_CONTROLLERS`` (the model-based family, "teacher", "policy").
        policy_checkpoint: a learned controller's checkpoint directory ("": its default).
        lift_height_m: commanded palm rise [m]; a lift succeeds with every object 10 cm
            up. Chosen when the arm's tracking fell short (objects rose 10-11 cm for
            0.15 m, before the wrist servos were stiffened). The arm now delivers the rise
            (the palm's median 0.1998 m of 0.20 on the transfer benchmark), and 0.15 m
            lifted no better on four tuning scenes after the wrist fix.
        cameras: simulate the three RGB-D cameras (needed by the vision policy and by
            estimated object poses).
        object_poses: where the model-based controllers read the objects' poses:
            "estimated" (the cameras' ``ObjectPoseEstimator``, as on a real cell) or
            "privileged" (the simulation's true state; for comparison, and for runs
            without cameras).
        pose_update_period_s: estimated poses: the cameras' tracking period
            (``LiftControllerConfig.pose_update_period_s``): by default every control
            update (50 Hz), so the controller sees a held object roll when it rolls [s].
        track_through_lift: estimated poses: the cameras keep tracking the objects through
            the lift (``LiftControllerConfig.track_through_lift``). With both, the
            estimates lifted as the true poses did on the transfer benchmark's tuning
            scenes (91 and 92 of 120 trials; ``benchmarks/RESULTS.md``), at about 90
            renders of the cameras per lift instead of 3; the controller's own defaults
            (10 Hz over the squeeze) stay the cheaper ones.
        contact_normals: the grasp-force QP's contact normals
            (``LiftControllerConfig.contact_normals``).
        closing_lead_s: how fast the fingers the reach left off their contacts close onto
            them (``LiftControllerConfig.closing_lead_s``; 0: the plain step) [s].
    """

    controller: str = "model_based"
    policy_checkpoint: str = ""
    lift_height_m: float = 0.20
    cameras: bool = True
    object_poses: str = "estimated"
    pose_update_period_s: float = 0.02
    track_through_lift: bool = True
    contact_normals: str = field(default_factory=lambda: LiftControllerConfig().contact_normals)
    closing_lead_s: float = field(default_factory=lambda: LiftControllerConfig().closing_lead_s)

    def ControllerConfig(self, controller: str = "model_based") -> LiftControllerConfig:
        """The lifting controller's settings for this request (``controller``: the resolved
        controller kind)."""
        return LiftControllerConfig(controller=controller, lift_height_m=self.lift_height_m,
                                    object_poses=self.object_poses,
                                    pose_update_period_s=self.pose_update_period_s,
                                    track_through_lift=self.track_through_lift,
                                    contact_normals=self.contact_normals,
                                    closing_lead_s=self.closing_lead_s)


@dataclass
class PipelineScenario:
    """One run of the pipeline; loads from YAML (``LoadPipelineScenario``).

    Attributes:
        scene: the objects and their placement.
        proposal: the candidate pre-grasps.
        selection: arm trials, proposal rounds and the reach's finger opening.
        lift: the lifting controller and the simulation's cameras.
        acquisition: what happens between the reach and the lift
            (``mgdrake.pipeline.acquire``: off, a closing leg, or look again and re-plan).
        perturbation: the ranges of the robustness trials' perturbations.
        seed: seeds the placement, the samplers, the planner and the trials.
    """

    scene: SceneRequest = field(default_factory=SceneRequest)
    proposal: ProposalRequest = field(default_factory=ProposalRequest)
    selection: SelectionRequest = field(default_factory=SelectionRequest)
    lift: LiftRequest = field(default_factory=LiftRequest)
    acquisition: AcquisitionConfig = field(default_factory=AcquisitionConfig)
    perturbation: PerturbationConfig = field(default_factory=PerturbationConfig)
    seed: int = 0

    def Validate(self) -> "PipelineScenario":
        """Checks the values; returns self.

        Raises:
            ScenarioError: a value out of its range (the message names the field).
        """
        count = (self.scene.num_objects if self.scene.num_objects is not None
                 else len(self.scene.objects))
        checks = [
            (1 <= count <= MAX_OBJECTS or bool(self.proposal.pregrasps),
             f"scene: 1 to {MAX_OBJECTS} objects, got {count}"),
            (self.proposal.sampler in SAMPLERS,
             f"proposal.sampler must be one of {', '.join(SAMPLERS)}, got "
             f"'{self.proposal.sampler}'"),
            (self.lift.controller in PIPELINE_CONTROLLERS,
             f"lift.controller must be one of {', '.join(PIPELINE_CONTROLLERS)}, got "
             f"'{self.lift.controller}'"),
            (self.lift.object_poses in OBJECT_POSE_SOURCES,
             f"lift.object_poses must be one of {', '.join(OBJECT_POSE_SOURCES)}, got "
             f"'{self.lift.object_poses}'"),
            (self.lift.cameras or self.lift.object_poses != "estimated"
             or self.lift.controller not in CONTROLLERS,
             "lift.object_poses: estimated needs lift.cameras: true (or use object_poses: "
             "privileged)"),
            (self.proposal.min_lifting >= 1,
             f"proposal.min_lifting must be >= 1, got {self.proposal.min_lifting}"),
            (0.0 <= self.selection.finger_opening <= 1.0,
             f"selection.finger_opening must be in [0, 1], got "
             f"{self.selection.finger_opening}"),
            (self.selection.arm_trials >= 0 and self.selection.robust_trials >= 0
             and self.selection.rounds >= 1,
             f"selection: arm_trials and robust_trials must be >= 0 and rounds >= 1, got "
             f"{self.selection.arm_trials}, {self.selection.robust_trials} and "
             f"{self.selection.rounds}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ScenarioError(message)
        try:
            self.acquisition.Validate()
        except MgdrakeError as e:
            raise ScenarioError(str(e)) from e
        return self


def ScenarioForScene(scenario: PipelineScenario, *, objects: list[str],
                     seed: int) -> PipelineScenario:
    """A copy of ``scenario`` for one scene of an evaluation: these objects, this seed."""
    scenario = copy.deepcopy(scenario)
    scenario.scene.objects, scenario.scene.num_objects = list(objects), None
    scenario.seed = seed
    return scenario


def LoadPipelineScenario(name: str = "Default", *, filename: Path = SCENARIOS_FILE,
                         text: str = "") -> PipelineScenario:
    """The named scenario of a scenarios file, with ``text`` (YAML) applied over it.

    Args:
        name: the scenario's key in the file.
        filename: the scenarios file.
        text: YAML overrides, e.g. ``"{selection: {arm_trials: 0}, seed: 3}"``.

    Raises:
        ScenarioError: no such file or scenario, a field that does not match the schema
            (the message names the scenarios the file has), or NaN or an infinity.
    """
    if not Path(filename).is_file():
        raise ScenarioError(f"no pipeline scenarios file {filename}")
    try:
        scenario = yaml_load_typed(schema=PipelineScenario, filename=str(filename),
                                   child_name=name)
        if text:
            scenario = yaml_load_typed(schema=PipelineScenario, data=text, defaults=scenario)
    except KeyError as e:
        import yaml  # deferred: only to list the names in the error
        names = ", ".join(yaml.safe_load(Path(filename).read_text()) or {})
        raise ScenarioError(f"no pipeline scenario '{name}' in {filename} (it has: "
                            f"{names})") from e
    except YAML_ERRORS as e:
        raise ScenarioError(f"pipeline scenario '{name}' of {filename}: {e}") from e
    problem = NonFiniteProblem(scenario)
    if problem:
        raise ScenarioError(f"pipeline scenario '{name}' of {filename}: {problem}")
    return scenario.Validate()


@dataclass
class TrialOutcome:
    """One simulated reach and lift.

    Attributes:
        success: every object rose at least the success height.
        object_heights_m: each object's final rise [m].
        max_object_displacement_mm: how far the reach moved the objects [mm].
        lost: per object, the phase it was lost in ("" when lifted; ``systems.episode_funnel``).
        acquisition: what closed-loop acquisition did ({} when off).
    """

    success: bool
    object_heights_m: list[float]
    max_object_displacement_mm: float
    lost: list[str] = field(default_factory=list)
    acquisition: dict = field(default_factory=dict)


@dataclass
class PipelineReport:
    """What a run did; ``ToJson()`` is the ``--report`` file.

    Attributes:
        stage: where the run stopped (``STAGES``; "done": it simulated).
        error: why it stopped early ("" when done).
        objects: the scene's object names.
        seed: the scenario's seed.
        sampler: the proposals' sampler (or ``file:PATH``).
        controller: the controller that lifted (after any fallback).
        policy_checkpoint: its checkpoint ("" for the model-based family).
        diffusion_checkpoint: the diffusion checkpoint the sampler read ("" for DFC alone
            or saved proposals).
        pregrasp: the executed candidate's metrics.
        reach: the executed reach (planning time, attempts, duration).
        rounds: proposal rounds drawn.
        timings_s: sample, optimize, plan (reach planning and arm trials) and simulate [s].
        trials: the simulations of the executed reach, in order.
        scene: the scene (not serialised).
        candidates: every proposed candidate, ranked per round (not serialised).
        executed: the executed ``Reach`` (not serialised).
        outcome: the first trial's ``EpisodeOutcome`` (time series, camera image).
        trajectory: the first trial as an exported ``JointTrajectory`` (not serialised;
            ``RunPipeline(export_trajectory=True)``), or None.
        trajectory_info: its summary (points, duration, export time) or the reason it could
            not be exported ({"error": ...}); serialised as ``trajectory`` when present.
    """

    stage: str = "scene"
    error: str = ""
    objects: list[str] = field(default_factory=list)
    seed: int = 0
    sampler: str = ""
    controller: str = ""
    policy_checkpoint: str = ""
    diffusion_checkpoint: str = ""
    pregrasp: dict = field(default_factory=dict)
    reach: dict = field(default_factory=dict)
    rounds: int = 0
    timings_s: dict = field(default_factory=dict)
    trials: list[TrialOutcome] = field(default_factory=list)
    scene: TabletopScene | None = None
    candidates: list = field(default_factory=list)
    executed: object = None
    outcome: object = None
    trajectory: object = None
    trajectory_info: dict = field(default_factory=dict)

    @property
    def success(self) -> bool:
        """The first trial lifted every object."""
        return bool(self.trials) and self.trials[0].success

    def ToJson(self) -> dict:
        """The report as JSON-able data."""
        if self.stage != "done" or not self.trials:
            return {"success": False, "stage": self.stage, "error": self.error,
                    "seed": self.seed, "objects": self.objects, "rounds": self.rounds,
                    "pregrasp": self.pregrasp, "reach": self.reach,
                    "timings_s": self.timings_s}
        names = self.scene.InstanceNames()
        first = self.trials[0]
        return {
            "success": self.success,
            "object_heights_m": dict(zip(names, first.object_heights_m)),
            "pregrasp": self.pregrasp,
            "reach": {**self.reach,
                      "max_object_displacement_mm": first.max_object_displacement_mm},
            "timings_s": self.timings_s,
            "seed": self.seed,
            "sampler": self.sampler,
            "controller": self.controller,
            "policy_checkpoint": self.policy_checkpoint,
            "diffusion_checkpoint": self.diffusion_checkpoint,
            "objects": self.objects,
            "rounds": self.rounds,
            "trials": [vars(t) for t in self.trials],
            **({"trajectory": self.trajectory_info} if self.trajectory_info else {}),
        }


def MakePipelineScene(request: SceneRequest, *, seed: int, warn=print) -> TabletopScene:
    """Places the requested objects (see ``SceneRequest``).

    Raises:
        MgdrakeError: an unknown object, or a mesh too large to rescale without a scale
            (``mgdrake.pipeline.user_meshes.UserMeshScale``).
    """
    if request.num_objects is not None:
        rng = np.random.default_rng(seed)
        names = [str(n) for n in rng.choice(ObjectNames(split="train"),
                                            size=request.num_objects, replace=False)]
    else:
        names = list(request.objects)
    # A mesh path's scale is resolved here, once, to a number that every stage's spec then
    # carries (``SceneObject.scale``); a registry name keeps its registry size.
    scales = [(request.scale if request.scale is not None else UserMeshScale(name, warn=warn))
              if IsMeshPath(name) else None for name in names]
    return SampleTabletopScene(names, seed=seed, scales=scales)


def ScenarioProposer(scenario: PipelineScenario, scene: TabletopScene, *, progress=print):
    """``propose(round) -> (ranked candidates, timings)`` for the scenario's sampler."""
    request = scenario.proposal
    config = ArmProposalConfig(
        len(scene.objects), sampler=request.sampler, optimize=request.optimize,
        batch_size=request.batch_size, steps=request.steps, refine_steps=request.refine_steps,
        diffusion_checkpoint=request.diffusion_checkpoint, min_lifting=request.min_lifting)

    def Propose(round_: int) -> tuple[list, dict]:
        return ProposePreGrasps(scene, config=config, seed=RoundSeed(scenario.seed, round_),
                                progress=progress)

    return Propose


def CachedProposer(propose, *, cache, scene: TabletopScene | None = None, progress=print):
    """``propose`` with each round's proposals saved to, and read back from, files.

    Args:
        propose: ``propose(round) -> (candidates, timings)``.
        cache: ``cache(round) -> Path``: the round's PreGrasp YAML; a JSON beside it (same
            stem) holds its timings, or the error of a round that proposed nothing, and the
            code version (``commit``), and is written last, so a round is cached only once
            complete.
        scene: the scene being proposed for: cached proposals made for another scene (the
            scene sampler changed since they were saved) are proposed again and replaced.
        progress: called with one line of text when a round comes from the cache.
    """
    def Propose(round_: int) -> tuple[list, dict]:
        path = Path(cache(round_))
        info_path = path.with_suffix(".json")
        if info_path.exists():
            info = json.loads(info_path.read_text())
            cached = [] if "error" in info else LoadPreGrasps(path)
            if scene is None or all(c.scene.SamePlacement(scene) for c in cached):
                if "error" in info:
                    raise NoPreGraspError(info["error"])
                progress(f"proposals from {path}")
                return cached, info
            progress(f"the proposals in {path} are for another placement of the objects; "
                     f"proposing again")
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            candidates, info = propose(round_)
        except NoPreGraspError as e:
            info_path.write_text(json.dumps({"error": str(e), "commit": ProcessStamp()[1]}))
            raise
        SavePreGrasps(path, candidates)
        # The code that proposed them (the process's, as in every PreGrasp's provenance).
        info_path.write_text(json.dumps({**info, "commit": ProcessStamp()[1]}))
        return candidates, info

    return Propose


def _SavedProposals(path: str, progress) -> tuple[TabletopScene, object]:
    """The first scene of a saved pre-grasp file and a proposer that returns its pre-grasps."""
    loaded = LoadPreGrasps(Path(path))
    scene = loaded[0].scene
    loaded = [c for c in loaded if c.scene.to_yaml() == scene.to_yaml()]
    progress(f"loaded {len(loaded)} pre-grasps of one scene from {path}")
    return scene, lambda round_: (loaded, {"sample": 0.0, "optimize": 0.0})


def RunPipeline(scenario: PipelineScenario, *, scene: TabletopScene | None = None,
                propose=None, perturbations: list[Perturbation | None] | None = None,
                meshcat: Meshcat | None = None, progress=print,
                export_trajectory: bool = False) -> PipelineReport:
    """Runs the pipeline (see the module docstring).

    Args:
        scenario: the run.
        scene: the scene to use instead of ``scenario.scene``'s draw.
        propose: ``propose(round) -> (candidates, timings)`` instead of the scenario's
            sampler (the end-to-end evaluation's proposal cache).
        perturbations: one simulated trial of the executed reach per entry (None: the
            planned scene); default: one unperturbed trial; empty: plan only.
        meshcat: record the first trial into it.
        progress: called with one line of text per step.
        export_trajectory: export the first trial as timed joint trajectories
            (``report.trajectory``, ``mgdrake.pipeline.export``); a run that cannot be
            exported (a joint past its limit) says why in ``report.trajectory_info``.

    Returns:
        The report; ``stage`` says where a run that could not finish stopped.
    """
    request = scenario.proposal
    report = PipelineReport(seed=scenario.seed, sampler=(
        f"file:{request.pregrasps}" if request.pregrasps else request.sampler),
        diffusion_checkpoint=str(request.diffusion_checkpoint or DEFAULT_CHECKPOINT_DIR)
        if "diffusion" in request.sampler and not request.pregrasps else "")
    start = time.perf_counter()
    try:
        scenario.Validate()
        rounds = scenario.selection.rounds
        if request.pregrasps:
            scene, propose = _SavedProposals(request.pregrasps, progress)
            rounds = 1
        elif scene is None:
            scene = MakePipelineScene(scenario.scene, seed=scenario.seed, warn=progress)
        report.scene, report.objects = scene, [o.name for o in scene.objects]
        progress("scene: " + ", ".join(
            f"{n} at ({o.translation[0]:.3f}, {o.translation[1]:.3f})"
            for n, o in zip(scene.InstanceNames(), scene.objects)))
        lifter = ResolveLiftController(
            scenario.lift.controller, num_objects=len(scene.objects),
            cameras=scenario.lift.cameras,
            checkpoint=scenario.lift.policy_checkpoint or None, warn=progress)
        report.controller, report.policy_checkpoint = lifter.name, lifter.checkpoint
        controller = scenario.lift.ControllerConfig(lifter.controller)
        clock = ProposalClock(propose or ScenarioProposer(scenario, scene, progress=progress))
        report.stage = "propose"
        chosen = time.perf_counter()
        try:
            reach = _Choose(scenario, clock, rounds=rounds, controller=controller,
                            policy=lifter.policy, progress=progress)
        finally:
            report.rounds, report.candidates = clock.rounds, clock.candidates
            # Planning and arm trials: the selection's time less the proposals' own.
            report.timings_s.update(sample=clock.sample_s, optimize=clock.optimize_s,
                                    plan=time.perf_counter() - chosen - clock.wall_s)
    except (MgdrakeError, ValueError) as e:
        if isinstance(e, NoReachError):
            report.stage = "reach"
        report.error = str(e)
        report.timings_s["total"] = time.perf_counter() - start
        return report
    report.stage, report.executed = "done", reach
    report.pregrasp = {k: reach.pregrasp.metrics[k] for k in REPORTED_METRICS
                       if k in reach.pregrasp.metrics}
    report.pregrasp["finger_positions"] = [float(q) for q in reach.pregrasp.finger_positions]
    report.reach = {"planned": True, "plan_time_s": reach.plan_time_s,
                    "attempts": reach.attempts, "duration_s": reach.timed.duration}
    perturbations = [None] if perturbations is None else perturbations
    if perturbations:
        progress(f"simulating the reach ({reach.timed.duration:.2f} s) and the {lifter.name} "
                 f"lift")
    simulate = time.perf_counter()
    for k, perturbation in enumerate(perturbations):
        if (perturbation is None and (meshcat is None or k > 0) and reach.trial_outcome
                is not None and reach.trial_cameras == scenario.lift.cameras):
            # The arm trial was this simulation (deterministic, same settings): reuse it.
            outcome = reach.trial_outcome
        else:
            outcome = SimulateReachAndLift(reach, controller=controller,
                                           cameras=scenario.lift.cameras,
                                           meshcat=meshcat if k == 0 else None,
                                           perturbation=perturbation, policy=lifter.policy,
                                           acquisition=scenario.acquisition)
        report.outcome = report.outcome or outcome
        report.trials.append(TrialOutcome(
            success=outcome.success, object_heights_m=outcome.object_heights_m,
            max_object_displacement_mm=outcome.max_object_displacement_mm,
            lost=outcome.funnel.lost,
            acquisition=dataclasses.asdict(outcome.acquisition) if outcome.acquisition else {}))
    report.timings_s["simulate"] = time.perf_counter() - simulate
    if export_trajectory and report.outcome is not None:
        exported = time.perf_counter()
        try:
            report.trajectory = ExportTrajectory(reach, report.outcome,
                                                 control_rate_hz=controller.rate_hz)
            report.trajectory_info = {"points": len(report.trajectory.times_s),
                                      "duration_s": report.trajectory.duration_s}
        except MgdrakeError as e:
            report.trajectory_info = {"error": str(e)}
        report.timings_s["export"] = report.trajectory_info["export_s"] = (
            time.perf_counter() - exported)
    report.timings_s["total"] = time.perf_counter() - start
    return report


def _Choose(scenario: PipelineScenario, clock, *, rounds: int,
            controller: LiftControllerConfig, policy, progress):
    """The reach to execute: by arm trials over proposal rounds, or the first reachable."""
    selection = scenario.selection
    if selection.arm_trials > 0:
        return ProposeAndChoose(clock, rounds=rounds, controller=controller, policy=policy,
                                max_trials=selection.arm_trials, seed=scenario.seed,
                                progress=progress, robust_trials=selection.robust_trials,
                                perturbation=scenario.perturbation,
                                finger_opening=selection.finger_opening,
                                acquisition=scenario.acquisition,
                                reach_config=selection.reach)
    return PlanFirstReachable(clock(0), seed=scenario.seed, progress=progress,
                              finger_opening=selection.finger_opening, config=selection.reach)
