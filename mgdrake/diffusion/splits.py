"""The object-combination splits of the paper's evaluation (Sec. IV-A), defined once.

- Gen-Pl: unseen placements of the training combinations (``TrainingPairs``).
- Gen-Com: ``HELD_OUT_PAIRS``, 8 pairs of distinct training objects that together cover all
  8 training objects (each object appears in exactly two of them). They are left out of
  diffusion training (``DiffusionConfig.exclude_held_out``).
- Gen-Geo: pairs of the out-of-domain objects (``OodPairs``: all 6 pairs of the 4 ``ood``
  objects).
- Gen-Geo-P: pairs of the procedural out-of-domain objects (``ProceduralPairs``: every pair
  of distinct objects of the ``ood_procedural`` split, made from pybullet's random meshes);
  not a row of the paper.
"""

import itertools

from mgdrake.dataset.synthesis_tasks import TrainingCombinations
from mgdrake.objects import ObjectNames

# Each of bulb camera cube cylinder duck knob mouse pear appears exactly twice.
HELD_OUT_PAIRS: tuple[tuple[str, str], ...] = (
    ("bulb", "mouse"), ("camera", "pear"), ("cube", "knob"), ("cylinder", "duck"),
    ("bulb", "cylinder"), ("camera", "knob"), ("cube", "mouse"), ("duck", "pear"),
)

# The paper's rows (Table II), evaluated by default, and the procedural out-of-domain row.
PAPER_SETTINGS = ("Gen-Pl", "Gen-Com", "Gen-Geo")
SETTINGS = (*PAPER_SETTINGS, "Gen-Geo-P")


def _Key(names) -> tuple[str, ...]:
    return tuple(sorted(names))


def IsHeldOut(names) -> bool:
    """Whether an object combination (any order) is one of the Gen-Com held-out pairs."""
    return _Key(names) in {_Key(p) for p in HELD_OUT_PAIRS}


def IsTrainingCombination(names) -> bool:
    """Whether a combination may be trained on: only training objects, and not held out."""
    train = set(ObjectNames(split="train"))
    return all(n in train for n in names) and not IsHeldOut(names)


def TrainingPairs() -> list[tuple[str, ...]]:
    """The two-object training combinations (same-object pairs included) minus the held out."""
    return [c for c in TrainingCombinations("train", max_objects=2)
            if len(c) == 2 and not IsHeldOut(c)]


def OodPairs() -> list[tuple[str, str]]:
    """All pairs of distinct out-of-domain objects."""
    return list(itertools.combinations(ObjectNames(split="ood"), 2))


def ProceduralPairs() -> list[tuple[str, str]]:
    """All pairs of distinct procedural out-of-domain objects (``ood_procedural``)."""
    return list(itertools.combinations(ObjectNames(split="ood_procedural"), 2))


def SettingCombinations(setting: str) -> list[tuple[str, ...]]:
    """The object combinations of an evaluation setting (``SETTINGS``).

    Raises:
        ValueError: an unknown setting.
    """
    if setting == "Gen-Pl":
        return TrainingPairs()
    if setting == "Gen-Com":
        return [tuple(p) for p in HELD_OUT_PAIRS]
    if setting == "Gen-Geo":
        return [tuple(p) for p in OodPairs()]
    if setting == "Gen-Geo-P":
        return ProceduralPairs()
    raise ValueError(f"unknown setting {setting!r}; use one of {SETTINGS}")
