"""The arm pipeline's lifting controllers: the model-based family or a learned policy.

``apps/plan_and_lift.py --controller`` and the end-to-end evaluation accept
``PIPELINE_CONTROLLERS``:

- ``model_based``, ``squeeze``, ``direct``: ``systems.lift_controller.LiftController``;
- ``teacher``: the state-based PPO teacher (``TEACHER_CHECKPOINT``, a residual on the
  model-based controller; it reads the objects' simulated poses);
- ``policy``: the vision student (``STUDENT_CHECKPOINT``), which sees the cameras' point
  cloud.

A learned controller whose default checkpoint is missing, or that was trained for another
number of objects, falls back to the model-based controller with a warning (the documented
path; the app then reports ``"controller": "model_based"``). A checkpoint that exists but
cannot be read is an error.
"""

from dataclasses import dataclass
from pathlib import Path

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.controller_config import (
    CONTROLLERS,
    LEARNED_CHECKPOINTS,
    POLICY,
    TEACHER,
)
from systems.lift_episode import EpisodeConfigError, LoadEpisodePolicy

STUDENT = POLICY  # the vision student is "the policy" of the app
PIPELINE_CONTROLLERS = (*CONTROLLERS, TEACHER, STUDENT)
FALLBACK = "model_based"


class LiftControllerError(MgdrakeError, ValueError):
    """A pipeline lifting controller cannot be used as asked."""


@dataclass
class PipelineController:
    """The controller that will lift.

    Attributes:
        name: the controller that runs (after any fallback).
        controller: the ``LiftControllerConfig.controller`` value (the model-based family
            name; for a residual policy, its reference).
        policy: the learned policy, or None.
        checkpoint: the policy's checkpoint directory ("" without one).
    """

    name: str
    controller: str
    policy: object | None = None
    checkpoint: str = ""


def ResolveLiftController(name: str, *, num_objects: int, cameras: bool,
                          checkpoint: Path | None = None, warn=print) -> PipelineController:
    """The controller called ``name``, with its policy loaded (see the module docstring).

    Args:
        name: one of ``PIPELINE_CONTROLLERS``.
        num_objects: objects in the scene (a teacher is built for a fixed number).
        cameras: whether the simulation renders (the student needs the point cloud).
        checkpoint: a learned controller's checkpoint directory (None: the default one; a
            given directory that is missing is an error, not a fallback).
        warn: called with the warning text of a fallback.

    Raises:
        LiftControllerError: an unknown name, an unreadable checkpoint, or the student
            without cameras.
    """
    if name in CONTROLLERS:
        return PipelineController(name=name, controller=name)
    if name not in (TEACHER, STUDENT):
        raise LiftControllerError(f"unknown lifting controller '{name}': choose one of "
                                  f"{', '.join(PIPELINE_CONTROLLERS)}")
    directory = Path(checkpoint) if checkpoint is not None else LEARNED_CHECKPOINTS[name]
    if checkpoint is None and not directory.is_dir():
        train = ("apps/train_policy.py" if name == TEACHER else "apps/distill_policy.py")
        warn(f"warning: no '{name}' checkpoint at {directory} (train one with {train}); "
             f"lifting with the {FALLBACK} controller instead")
        return PipelineController(name=FALLBACK, controller=FALLBACK)
    try:
        policy = LoadEpisodePolicy(str(directory), cameras=cameras)
    except EpisodeConfigError as e:
        raise LiftControllerError(f"the '{name}' controller: {e}") from e
    if policy.config.variant == "teacher" and policy.config.num_objects != num_objects:
        warn(f"warning: the '{name}' policy in {directory} was trained for "
             f"{policy.config.num_objects} objects and the scene has {num_objects}; lifting "
             f"with the {FALLBACK} controller instead")
        return PipelineController(name=FALLBACK, controller=FALLBACK)
    return PipelineController(name=name, controller=FALLBACK, policy=policy,
                              checkpoint=str(directory))
