"""``--controller policy`` is the vision student in every app, ``teacher`` the residual teacher,
and the untrained smoke-test checkpoint is reached only by naming it."""

import re
from pathlib import Path

import yaml

from mgdrake.evaluation.lift import EvaluationConfig
from mgdrake.lifting.controller_config import (
    LEARNED_CHECKPOINTS,
    POLICY,
    STUDENT_CHECKPOINT,
    TEACHER,
    TEACHER_CHECKPOINT,
)
from mgdrake.pipeline.lift_controllers import ResolveLiftController
from mgdrake.pipeline.run import SCENARIOS_FILE, LoadPipelineScenario

ROOT = Path(__file__).resolve().parents[1]
# The smoke checkpoint by path or by name (not teacher_residual).
SMOKE = re.compile(r"lift_policy/teacher(?!_)\b|SMOKE_TEST_CHECKPOINT|/ \"teacher\"")


def test_each_learned_controller_name_runs_one_checkpoint_in_every_app():
    assert LEARNED_CHECKPOINTS == {POLICY: STUDENT_CHECKPOINT, TEACHER: TEACHER_CHECKPOINT}
    # evaluate --lift
    assert Path(EvaluationConfig().policy_checkpoint) == STUDENT_CHECKPOINT
    assert Path(EvaluationConfig().teacher_checkpoint) == TEACHER_CHECKPOINT
    # plan_and_lift and evaluate --end-to-end: no scenario names another checkpoint, so the
    # pipeline resolves the name alone.
    for name in yaml.safe_load(SCENARIOS_FILE.read_text()):
        assert LoadPipelineScenario(name).lift.policy_checkpoint == "", name
    policy = ResolveLiftController(POLICY, num_objects=2, cameras=True)
    assert (policy.name, Path(policy.checkpoint)) == (POLICY, STUDENT_CHECKPOINT)
    assert policy.policy.config.variant == "student"
    teacher = ResolveLiftController(TEACHER, num_objects=2, cameras=False)
    assert (teacher.name, Path(teacher.checkpoint)) == (TEACHER, TEACHER_CHECKPOINT)
    assert teacher.policy.config.variant == "teacher" and teacher.policy.config.residual


def test_no_code_or_config_outside_the_tests_names_the_smoke_checkpoint():
    """Its one definition aside: a default or an example that ran it would lift with an
    untrained policy (0 % success) and look like a result."""
    named = []
    for folder in ("apps", "mgdrake", "systems", "benchmarks"):
        for path in sorted((ROOT / folder).rglob("*")):
            if path.suffix not in (".py", ".yaml", ".sh") or not path.is_file():
                continue
            for number, line in enumerate(path.read_text().splitlines(), 1):
                if SMOKE.search(line):
                    named.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert len(named) == 1 and named[0].startswith("mgdrake/lifting/controller_config.py:"), named
    assert named[0].endswith('SMOKE_TEST_CHECKPOINT = POLICY_CHECKPOINTS / "teacher"'), named
