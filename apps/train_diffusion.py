"""Trains the diffusion pre-grasp sampler on a Grasp'Em dataset, resumably, on the CPU.

Re-running the same command continues from the last checkpoint in ``--out`` (only the
options given on the command line override the checkpoint's config; changing the model then
is an error). SIGTERM or Ctrl-C saves a checkpoint before exiting, so it can run in the
background::

    nohup .venv/bin/python apps/train_diffusion.py --data data/graspem \\
        --out checkpoints/diffusion --steps 20000 > /tmp/train_diffusion.log 2>&1 &

The output directory gets ``config.yaml``, ``weights.safetensors`` (EMA weights, what
``mgdrake.diffusion.sampler`` loads), ``log.csv``, ``MODEL_CARD.md`` and the resume state
(``state.json``, ``train_state-<step>/``; not for committing). ``--init-from DIR``
starts a new run from another checkpoint's weights, to fine-tune it on a larger dataset.
"""

import argparse
import json
import shlex
import sys
import time
from collections import Counter
from pathlib import Path

import torch

from mgdrake.diffusion import checkpoint
from mgdrake.diffusion.config import DiffusionConfig
from mgdrake.diffusion.data import BuildExamples, LoadTrainingBatches
from mgdrake.diffusion.pointcloud import ObjectPointBank
from mgdrake.diffusion.representation import HandRepresentation
from mgdrake.diffusion.train import Trainer
from mgdrake.errors import MgdrakeError
from mgdrake.hand.hand_model import HandModel


def MakeConfig(args: argparse.Namespace) -> DiffusionConfig:
    """The checkpoint's config (when resuming) or ``--config``/defaults, with CLI overrides."""
    saved = Path(args.out) / checkpoint.CONFIG_NAME
    if checkpoint.ReadState(args.out) is not None:
        config = DiffusionConfig.Load(saved)
    elif args.config:
        config = DiffusionConfig.Load(args.config)
    else:
        config = DiffusionConfig()
    overrides = {
        ("train", "steps"): args.steps, ("train", "batch_size"): args.batch_size,
        ("train", "learning_rate"): args.learning_rate, ("train", "seed"): args.seed,
        ("train", "threads"): args.threads, ("train", "checkpoint_every"): args.checkpoint_every,
        ("train", "log_every"): args.log_every, (None, "representation"): args.representation,
    }
    for (section, name), value in overrides.items():
        if value is not None:
            setattr(getattr(config, section) if section else config, name, value)
    if args.no_object_embedding:
        config.denoiser.object_embedding = False
    if args.include_held_out:
        config.exclude_held_out = False
    return config.Validate()


def WriteModelCard(out: Path, *, config: DiffusionConfig, data: Path, records: int,
                   combinations: Counter, summary: dict, parameters: int,
                   command: str, init_from: str | None = None) -> None:
    """Writes ``MODEL_CARD.md``: data, command, configuration and measured numbers."""
    weights = out / checkpoint.WEIGHTS_NAME
    size_mb = weights.stat().st_size / 1e6 if weights.exists() else float("nan")
    rows = "\n".join(f"| {c} | {n} |" for c, n in sorted(combinations.items()))
    methods = ", ".join(sorted(summary.get("methods", [])))
    lines = [
        "# Diffusion pre-grasp sampler: model card", "",
        f"- **Data:** `{data}`: {records} training records ({methods}), "
        f"{len(combinations)} combinations; held-out Gen-Com pairs excluded: "
        f"{config.exclude_held_out}.",
        f"- **Command:** `{command}`",
        *([f"- **Fine-tuned from:** the weights of `{init_from}` (their own card gives how "
           "they were trained)."] if init_from else []),
        f"- **Model:** {config.representation} representation, object embedding "
        f"{config.denoiser.object_embedding}, {parameters:,} parameters, "
        f"weights {size_mb:.1f} MB (EMA, safetensors).",
        f"- **Schedule:** T = {config.schedule.num_steps}, {config.schedule.beta_schedule} "
        f"betas, sampling with {config.schedule.sampling_steps} respaced steps.",
        f"- **Training:** {summary['step']} steps of batch {config.train.batch_size}, "
        f"{summary['seconds'] / 3600:.2f} h of step wall time in total "
        f"({config.train.threads} torch threads).",
        f"- **Loss (epsilon MSE, normalised units):** last logged {summary['loss']}, "
        f"validation (EMA) {summary['validation_loss']}. Full curve: `log.csv`.",
        "", "| combination | records |", "|---|---|", rows, "",
        "Pre-grasp quality (Q1, PN, Div before/after the program) is measured by "
        "`mgdrake.evaluation.pregrasp.EvaluatePregrasp`, not here.", "",
    ]
    (out / "MODEL_CARD.md").write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, required=True, help="Grasp'Em dataset directory")
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    parser.add_argument("--config", type=Path, help="a DiffusionConfig YAML to start from")
    parser.add_argument("--steps", type=int, help="total optimiser steps")
    parser.add_argument("--batch-size", type=int)
    parser.add_argument("--learning-rate", type=float)
    parser.add_argument("--seed", type=int)
    parser.add_argument("--threads", type=int, help="torch CPU threads")
    parser.add_argument("--checkpoint-every", type=int)
    parser.add_argument("--log-every", type=int)
    parser.add_argument("--representation", choices=("keypoints", "joints"))
    parser.add_argument("--no-object-embedding", action="store_true",
                        help="the 'w/o Obj Embd' ablation")
    parser.add_argument("--include-held-out", action="store_true",
                        help="train on the Gen-Com held-out pairs too")
    parser.add_argument("--init-from", type=Path,
                        help="a sampler checkpoint to fine-tune (a new --out starts from its "
                             "weights; its model settings must match)")
    args = parser.parse_args(argv)
    command = " ".join(shlex.quote(a) for a in [".venv/bin/python", "apps/train_diffusion.py",
                                                *(sys.argv[1:] if argv is None else argv)])
    try:
        config = MakeConfig(args)
        torch.set_num_threads(max(1, config.train.threads))
        start = time.perf_counter()
        batches = LoadTrainingBatches(args.data, exclude_held_out=config.exclude_held_out)
        representation = HandRepresentation(config.representation,
                                             HandModel(dtype=torch.float64))
        examples = BuildExamples(batches, config=config, representation=representation,
                                 bank=ObjectPointBank(bank_size=config.point_bank_size,
                                                      seed=config.point_cloud_seed))
        print(f"{len(examples)} examples from {len(batches)} shards in "
              f"{time.perf_counter() - start:.1f} s", file=sys.stderr)
        trainer = Trainer(config=config, examples=examples,
                          token_shape=representation.token_shape, out_dir=args.out,
                          init_from=args.init_from)
        print(f"{trainer.num_parameters:,} parameters; resuming at step {trainer.step}",
              file=sys.stderr)
        summary = trainer.Run(progress=lambda row: print(json.dumps(row), file=sys.stderr,
                                                         flush=True))
        summary["methods"] = sorted({str(b.provenance.get("method")) for b in batches})
        WriteModelCard(args.out, config=trainer.config, data=args.data, records=len(examples),
                       combinations=Counter(examples.combinations), summary=summary,
                       parameters=trainer.num_parameters, command=command,
                       init_from=trainer.init_from)
    except MgdrakeError as e:
        print(f"train_diffusion: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in summary.items() if k != "methods"}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
