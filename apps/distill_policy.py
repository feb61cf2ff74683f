"""Distils the state-based lifting teacher into the vision-based student with DAgger, resumably.

    .venv/bin/python apps/distill_policy.py --teacher checkpoints/lift_policy/teacher_residual \\
        --out out/student --pregrasps tests/data/pregrasps_small.yaml \\
        --iterations 10 --episodes-per-iteration 8 --seed 0 --workers 2

Episodes render the lifting station's three RGB-D cameras (``WithCameras``) for the
student's point cloud, about 0.13 s of CPU per control step, so a 1.8 s episode (90 steps)
takes some 12 s. Re-running the same command on the same ``--out`` continues from the last
completed iteration (the saved ``dagger_config.yaml`` is used; only ``--iterations`` and
``--workers`` may change on resume). ``--out`` gets the student checkpoint in
``student/`` (``LoadPolicyCheckpoint``; also ``iterations/NNNN/`` per iteration), the
aggregated samples in ``data/`` and ``log.csv``; see ``mgdrake/learning/dagger.py``.
A new run's student copies the teacher's action mapping; ``--config`` gives a full
``DaggerConfig`` YAML instead (e.g. fewer or smaller cameras). A clear failure (bad input,
an inconsistent ``--out``) prints one ``distill_policy: error: ...`` line and exits with
status 2.
"""

import argparse
import sys
from pathlib import Path

import torch

from mgdrake.errors import MgdrakeError
from mgdrake.learning.dagger import (
    CONFIG_NAME,
    DaggerConfig,
    RunDagger,
    StudentConfigFor,
    TeacherExpert,
)
from mgdrake.lifting.policy import LoadPolicyCheckpoint
from mgdrake.typed_yaml import ReadConfigFile


def MakeConfig(args: argparse.Namespace, teacher_config) -> DaggerConfig:
    """The run's saved config (resuming), else ``--config`` or defaults, with CLI options."""
    saved = Path(args.out) / CONFIG_NAME
    if saved.is_file():
        config = DaggerConfig.from_yaml(saved.read_text())
    elif args.config:
        config = DaggerConfig.from_yaml(ReadConfigFile(args.config))
    else:
        config = DaggerConfig(student=StudentConfigFor(teacher_config))
    if args.iterations is not None:
        config.iterations = args.iterations
    if args.workers is not None:
        config.num_workers = args.workers
    if not saved.is_file():  # the rest would change a running experiment
        for value, name in ((args.episodes_per_iteration, "episodes_per_iteration"),
                            (args.pregrasps, "pregrasps"), (args.seed, "seed"),
                            (args.episode_s, "episode_s")):
            if value is not None:
                setattr(config, name, value)
    return DaggerConfig.from_yaml(config.to_yaml())  # validates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--teacher", required=True, help="teacher policy checkpoint directory")
    parser.add_argument("--out", required=True, help="output directory (resumed if present)")
    parser.add_argument("--config", help="DaggerConfig YAML for a new run")
    parser.add_argument("--iterations", type=int, help="DAgger iterations in total")
    parser.add_argument("--episodes-per-iteration", type=int)
    parser.add_argument("--pregrasps", help="pre-grasp YAML the episodes start from")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--episode-s", type=float, help="simulated seconds per episode")
    parser.add_argument("--workers", type=int, help="episode worker processes")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (fitting)")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        teacher = LoadPolicyCheckpoint(Path(args.teacher))
        config = MakeConfig(args, teacher.config)
        RunDagger(config=config, expert=TeacherExpert(teacher), out_dir=Path(args.out),
                  log=lambda line: print(line, flush=True))
    except MgdrakeError as e:
        print(f"distill_policy: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
