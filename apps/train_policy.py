"""Trains the state-based lifting teacher with goal-conditioned PPO, resumably, on the CPU.

Re-running the same command continues from the last completed iteration in ``--out``
(the saved ``train_config.yaml`` is used; only ``--iterations`` may change on resume). It
can run in the background::

    nohup .venv/bin/python apps/train_policy.py --out out/teacher \\
        --pregrasps data/pregrasps.yaml --iterations 500 --workers 2 > /tmp/ppo.log 2>&1 &

A residual teacher with the curriculum, on the program-refined pairs (a Grasp'Em
directory)::

    nohup .venv/bin/python apps/train_policy.py --out /tmp/ppo_residual --residual \\
        --curriculum 50 150 --pregrasps benchmarks/data/dfc_program_pairs \\
        --iterations 300 --workers 1 > /tmp/ppo_residual.log 2>&1 &

The output directory gets ``config.yaml`` + ``policy.safetensors`` (what
``LiftPolicySystem`` loads via ``LoadPolicyCheckpoint``), ``train_config.yaml``,
``log.csv`` (one row per iteration), and the resume state (``state.json``,
``optimizer.safetensors``). ``--residual`` (a new run) trains a residual policy on the
model-based ``LiftController``, which lifts most refined pre-grasps on its own, so PPO
starts from its success rate instead of from nothing. ``--curriculum P2 P3`` turns on the
paper's curriculum (``mgdrake.learning.curriculum``): synthetic pre-grasps, then from
iteration P2 a mix with imprecise ones (objects moved by up to 10 mm), from P3 mostly
imprecise ones; ``log.csv`` records each iteration's phase. ``--action-hold-s S`` (a new
run) makes the policy act every S seconds and hold its action in between, so exploration
lasts long enough for the fingers to feel it (keep the episode a whole number of holds).
``--ray-address local`` runs the ``--workers`` rollout workers as Ray actors on a Ray
instance started here (listening on 127.0.0.1 only); ``--ray-address ADDRESS`` (or
``auto``) joins a running cluster (see the README); both need ``pip install 'mgdrake[ray]'``.
``--evaluate`` then runs the mean policy once from every pre-grasp and prints its success
rate as JSON; rerunning a finished run's command with ``--evaluate`` evaluates its last
checkpoint without training further. A clear failure (bad input, an inconsistent
``--out``) prints one ``train_policy: error: ...`` line and exits with status 2.
"""

import argparse
import json
import sys
from pathlib import Path

import torch

from mgdrake.errors import MgdrakeError
from mgdrake.learning.ppo import PpoTrainConfig
from mgdrake.learning.rollout import EvaluatePolicy
from mgdrake.learning.train_ppo import TRAIN_CONFIG_NAME, Train
from mgdrake.lifting.policy import LoadPolicyCheckpoint
from mgdrake.make_executor import AddRayAddressArgument
from mgdrake.typed_yaml import ReadConfigFile


def MakeConfig(args: argparse.Namespace) -> PpoTrainConfig:
    """The run's saved config (resuming), else ``--config`` or defaults, with CLI options."""
    saved = Path(args.out) / TRAIN_CONFIG_NAME
    resuming = saved.is_file()
    if resuming:
        config = PpoTrainConfig.from_yaml(saved.read_text())
    elif args.config:
        config = PpoTrainConfig.from_yaml(ReadConfigFile(args.config))
    else:
        config = PpoTrainConfig()
    if args.iterations is not None:
        config.iterations = args.iterations
    if not resuming:  # the rest would change a running experiment
        for value, section, name in (
                (args.steps_per_iteration, config, "steps_per_iteration"),
                (args.workers, config, "num_workers"), (args.seed, config, "seed"),
                (args.pregrasps, config.rollout, "pregrasps"),
                (args.episode_s, config.rollout, "episode_s"),
                (args.hidden, config.policy, "hidden_sizes"),
                (args.minibatch_size, config.ppo, "minibatch_size"),
                (args.action_hold_s, config.policy, "action_hold_s")):
            if value is not None:
                setattr(section, name, value)
        if args.residual:
            config.policy.residual = True
        if args.curriculum:
            config.curriculum.enabled = True
            config.curriculum.phase_starts = list(args.curriculum)
    return PpoTrainConfig.from_yaml(config.to_yaml())  # validates


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True, help="checkpoint directory (resumed if present)")
    parser.add_argument("--config", help="PpoTrainConfig YAML for a new run")
    parser.add_argument("--iterations", type=int, help="total PPO iterations")
    parser.add_argument("--action-hold-s", type=float,
                        help="new run: the policy acts every this many seconds and holds its "
                             "action in between (PolicyConfig.action_hold_s; 0: every period)")
    parser.add_argument("--steps-per-iteration", type=int, help="control steps per iteration")
    parser.add_argument("--workers", type=int, help="rollout worker processes")
    parser.add_argument("--seed", type=int)
    parser.add_argument("--pregrasps", help="pre-grasp YAML or Grasp'Em dataset directory the "
                                            "episodes start from")
    parser.add_argument("--episode-s", type=float, help="simulated seconds per episode")
    parser.add_argument("--hidden", type=int, nargs="+", help="hidden layer widths")
    parser.add_argument("--minibatch-size", type=int)
    parser.add_argument("--residual", action="store_true",
                        help="new run: the policy corrects the model-based LiftController "
                             "(PolicyConfig.residual) instead of acting alone")
    parser.add_argument("--curriculum", type=int, nargs=2, metavar=("P2", "P3"),
                        help="new run: the Sec. III-C curriculum, phases 2 and 3 beginning at "
                             "these iterations (fractions: the config's curriculum section)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (learner)")
    AddRayAddressArgument(parser, what="the rollout workers (as Ray actors)")
    parser.add_argument("--evaluate", action="store_true",
                        help="after training, run the mean policy once from every pre-grasp "
                             "and print the success rate as JSON")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    try:
        config = MakeConfig(args)
        Train(config=config, out_dir=Path(args.out), ray_address=args.ray_address,
              log=lambda line: print(line, flush=True))
        if args.evaluate:
            print(json.dumps({"evaluation": EvaluatePolicy(LoadPolicyCheckpoint(args.out),
                                                           config=config)}), flush=True)
    except MgdrakeError as e:
        print(f"train_policy: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
