"""The perturbation protocol's command-line options, shared by the apps that perturb trials.

``apps/evaluate.py`` and ``apps/replay.py`` take the same ranges: ``--pose-noise-mm``,
``--friction LOW,HIGH`` and ``--mass-scale LOW,HIGH`` over a ``PerturbationConfig``
(``mgdrake.lifting.perturbation``), whose fields are the defaults.
"""

import argparse
from dataclasses import replace

from mgdrake.lifting.perturbation import PerturbationConfig


def _Range(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 2 or values[0] > values[1]:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH with LOW <= HIGH, got '{text}'")
    return values


def AddPerturbationArguments(parser) -> None:
    """Adds ``--pose-noise-mm``, ``--friction`` and ``--mass-scale`` to a parser or group."""
    parser.add_argument("--pose-noise-mm", type=float, default=None,
                        help="largest horizontal object displacement [mm] (default: "
                             "PerturbationConfig's)")
    parser.add_argument("--friction", type=_Range, default=None,
                        help="object friction range LOW,HIGH (default: PerturbationConfig's)")
    parser.add_argument("--mass-scale", type=_Range, default=None,
                        help="object mass factor range LOW,HIGH (default: "
                             "PerturbationConfig's)")


def PerturbationFromArguments(args: argparse.Namespace,
                              base: PerturbationConfig) -> PerturbationConfig:
    """``base`` with the ranges given on the command line."""
    given = {"position_noise_m": None if args.pose_noise_mm is None
             else args.pose_noise_mm / 1000, "friction_range": args.friction,
             "mass_scale_range": args.mass_scale}
    return replace(base, **{k: v for k, v in given.items() if v is not None})
