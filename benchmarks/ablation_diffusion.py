#!/usr/bin/env python3
"""The diffusion sampler's ablation (paper Table III a) on Gen-Pl: prints the rows as JSON.

Train the three rows alike first (same data and steps) into ROOT/ours, ROOT/joints
(``--representation joints``) and ROOT/no_embedding (``--no-object-embedding``) with
``apps/train_diffusion.py``; this script samples each on the same scenes, refines with the
Drake program (``mgdrake.evaluation.pregrasp.EvaluateAblation``) and writes
``OUT/ablation.json`` and ``OUT/ablation.md``.

    .venv/bin/python benchmarks/ablation_diffusion.py --root /work/ablation --num-scenes 4 \\
        --seed 0 --out /work/ablation/eval
"""

import argparse
import json
import sys
from pathlib import Path

import torch

from mgdrake.evaluation.pregrasp import EvaluateAblation

ROWS = {"Ours": "ours", "Joint Angles": "joints", "w/o Obj Embd": "no_embedding"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, required=True, help="holds the three checkpoints")
    parser.add_argument("--num-scenes", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = EvaluateAblation({name: args.root / sub for name, sub in ROWS.items()},
                            args.num_scenes, args.seed, args.out, timing_batch=0,
                            progress=lambda line: print(line, file=sys.stderr, flush=True))
    print(json.dumps({name: {k: row[k] for k in ("before", "after")}
                      for name, row in rows.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
