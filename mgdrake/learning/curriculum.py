"""The lifting teacher's training curriculum (paper Sec. III-C): precise, then imprecise grasps.

Refined pre-grasps are still imperfect, and reaching them can push the objects. A policy
trained only on synthetic pre-grasps fails on such grasps, and one trained on them from the
start learns little, because its goals (the pre-grasp's object poses in the palm frame) no
longer match where the objects are. The paper therefore trains in three phases:

1. synthetic pre-grasps only;
2. imprecise pre-grasps mixed with synthetic ones;
3. mostly imprecise pre-grasps.

Here an imprecise episode starts from a synthetic pre-grasp whose objects are moved before
the episode (``mgdrake.lifting.perturbation.PerturbScene``; by default each by up to 10 mm
in the table plane), while the policy's goals stay the pre-grasp's, so its observation
carries the distorted goal the paper describes. ``CurriculumConfig`` sets when phases 2 and 3 begin and which fraction of each
phase's episodes is imprecise; the rollout workers draw each episode's kind with
``ImpreciseFraction(config, iteration)`` and log the phase of every iteration.
"""

from dataclasses import dataclass, field

from mgdrake.errors import MgdrakeError
from mgdrake.lifting.perturbation import PerturbationConfig

PHASES = 3


class CurriculumError(MgdrakeError, ValueError):
    """A curriculum configuration is invalid."""


def _ObjectsMovedBy10mm() -> PerturbationConfig:
    return PerturbationConfig(position_noise_m=0.01, yaw_noise_deg=0.0, friction_range=[],
                              mass_scale_range=[1.0, 1.0])


@dataclass
class CurriculumConfig:
    """The three training phases of Sec. III-C.

    Attributes:
        enabled: False: every episode starts from a synthetic pre-grasp (phase 1 throughout).
        phase_starts: the iterations at which phases 2 and 3 begin (0-based, the iteration
            about to be collected; ``[p2, p3]`` with 0 <= p2 <= p3).
        imprecise_fractions: the fraction of episodes that start from an imprecise
            pre-grasp in phases 1, 2 and 3 (each in [0, 1]).
        imprecise: how an imprecise pre-grasp differs from its synthetic one (each object
            moved by up to ``position_noise_m`` in the table plane; friction and mass
            unchanged by default).
    """

    enabled: bool = False
    phase_starts: list[int] = field(default_factory=lambda: [50, 150])
    imprecise_fractions: list[float] = field(default_factory=lambda: [0.0, 0.5, 0.9])
    imprecise: PerturbationConfig = field(default_factory=_ObjectsMovedBy10mm)

    def Validate(self) -> "CurriculumConfig":
        """Checks the values; returns self.

        Raises:
            CurriculumError: phase starts that are not two ordered non-negative iterations,
                or fractions that are not three values in [0, 1].
        """
        starts, fractions = self.phase_starts, self.imprecise_fractions
        if len(starts) != PHASES - 1 or not 0 <= starts[0] <= starts[1]:
            raise CurriculumError(f"curriculum.phase_starts must be [p2, p3] with "
                                  f"0 <= p2 <= p3 (the iterations at which phases 2 and 3 "
                                  f"begin), got {starts}")
        if len(fractions) != PHASES or not all(0.0 <= f <= 1.0 for f in fractions):
            raise CurriculumError(f"curriculum.imprecise_fractions must be three fractions "
                                  f"in [0, 1] (phases 1, 2, 3), got {fractions}")
        return self


def CurriculumPhase(config: CurriculumConfig, iteration: int) -> int:
    """The phase (1, 2 or 3) of 0-based ``iteration``; always 1 when not enabled."""
    if not config.enabled:
        return 1
    return 1 + sum(iteration >= start for start in config.phase_starts)


def ImpreciseFraction(config: CurriculumConfig, iteration: int) -> float:
    """The fraction of ``iteration``'s episodes that start from imprecise pre-grasps."""
    if not config.enabled:
        return 0.0
    return config.imprecise_fractions[CurriculumPhase(config, iteration) - 1]
