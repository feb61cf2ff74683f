"""DFC warm-started by the diffusion sampler: the ``diffusion+dfc`` sampler.

The diffusion sampler proposes hands in the right place around the objects, but its
proposals penetrate them by about 15 mm and none holds force closure (benchmarks/RESULTS.md,
"Diffusion pre-grasp sampler"); DFC from its own random palm poses spends many of its
annealed-Langevin steps getting the hand there. Here every DFC chain starts from one
diffusion sample instead (``synthesis.InitialGrasps``), with contacts drawn near the objects
as usual, and runs DFC's schedule; the filters and the exact measurements are DFC's. On 6
Gen-Pl scenes x 64 chains it accepted 133 grasps against plain DFC's 88, of the same quality
(benchmarks/RESULTS.md, "DFC warm-started by diffusion"); with 600 + 150 steps only 33.
"""

from dataclasses import replace
from pathlib import Path

import torch

from mgdrake.diffusion.sampler import DEFAULT_CHECKPOINT_DIR, DiffusionSampler
from mgdrake.grasp.pregrasp import HandArrays, PreGrasp
from mgdrake.grasp.proposals import SynthesizePreGrasps
from mgdrake.grasp.synthesis import InitialGrasps, SynthesisConfig
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import TabletopScene

METHOD = "diffusion+dfc"


def InitialGraspsOf(pregrasps: list[PreGrasp]) -> InitialGrasps:
    """The palm poses and finger joints of pre-grasps as synthesis starting points."""
    return InitialGrasps(*(torch.as_tensor(a) for a in HandArrays(pregrasps)))


class WarmStartedDfcSampler:
    """``sample(scene, n, palm_direction=None, seed=0)``: the accepted grasps of n DFC
    chains started from n diffusion samples.

    Args:
        checkpoint_dir: the diffusion checkpoint.
        config: DFC settings (its ``batch_size`` is ignored: one chain per sample).
    """

    def __init__(self, checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR, *,
                 config: SynthesisConfig = SynthesisConfig()):
        self.diffusion = DiffusionSampler(checkpoint_dir)
        self.config = config
        self.hand = HandModel()

    def sample(self, scene: TabletopScene, n: int, palm_direction=None,
               seed: int = 0) -> list[PreGrasp]:
        """Up to ``n`` accepted pre-grasps.

        ``palm_direction`` steers the diffusion samples; without it they take the synthesis
        config's ``finger_direction`` (the direction DFC's own chains start in, within its
        ``finger_spread_deg``), where it has one: on the arm, fingers away from its base. A
        scene with more objects than the model takes gets plain DFC chains (method "dfc").
        """
        names = "+".join(o.name for o in scene.objects)
        if len(scene.objects) > self.diffusion.config.denoiser.max_objects:
            # More objects than the model takes: DFC's chains start their own way.
            return SynthesizePreGrasps(self.hand, scene, seed=seed,
                                       config=replace(self.config, batch_size=n),
                                       method="dfc", task_key=f"{METHOD}:{names}")
        spread = 0.0
        if palm_direction is None and self.config.finger_direction is not None:
            palm_direction, spread = self.config.finger_direction, self.config.finger_spread_deg
        proposals = self.diffusion.sample(scene, n, palm_direction=palm_direction, seed=seed,
                                          palm_spread_deg=spread)
        return SynthesizePreGrasps(self.hand, scene, seed=seed,
                                   config=replace(self.config, batch_size=n), method=METHOD,
                                   task_key=f"{METHOD}:{names}",
                                   initial=InitialGraspsOf(proposals))
