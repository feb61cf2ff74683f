"""The diffusion pre-grasp sampler: ``sample(scene, n, palm_direction=None, seed=0)``.

For a ``TabletopScene`` it returns ``n`` candidate ``PreGrasp`` records, deterministically
for a given seed:

1. a canonical frame per sample (``canonical``): around the objects' centre, rotated so the
   desired palm direction (its horizontal projection) is the training alignment axis +x. With
   ``palm_direction=None`` each sample gets its own seeded uniform random direction;
2. each object's point cloud (a seeded view of its surface-point bank) in that frame, encoded
   once; DDPM sampling of the normalised hand vector (``ddpm.Sample``, EMA weights);
3. decoding: keypoint IK (or the joint vector), then X_WH = X_WC X_CH;
4. contacts: the nearest distinct contact candidates per object (``contacts``). The pre-grasp
   program is expected to refine hand and contacts.

Each PreGrasp has empty ``energies``; ``metrics["ik_keypoint_error_mm"]`` is the largest
distance between the sampled keypoints and the decoded hand's, and
``metrics["contact_distance_mm"]`` the largest |distance| of an assigned contact to its
object. Q1 and PN are left to the evaluation (``evaluate``), which measures them exactly.
"""

import hashlib
import time
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

import mgdrake
from mgdrake.diffusion.canonical import (
    CanonicalFrames,
    DirectionYaw,
    Inverse,
    PoseVectors,
    SceneCentre,
)
from mgdrake.diffusion.checkpoint import WEIGHTS_NAME, LoadSamplerWeights, TrainHint
from mgdrake.diffusion.config import CheckpointError, DiffusionError
from mgdrake.diffusion.contacts import NearestContacts
from mgdrake.diffusion.ddpm import NoiseSchedule, Sample
from mgdrake.diffusion.keypoint_ik import KeypointIkConfig
from mgdrake.diffusion.model import GraspDiffusionModel
from mgdrake.diffusion.pointcloud import (
    CloudsInFrame,
    MakeObjectViews,
    ObjectKey,
    ObjectPointBank,
    ObjectViews,
    SelectViews,
)
from mgdrake.diffusion.representation import HandRepresentation
from mgdrake.diffusion.surface import ObjectSurfaces
from mgdrake.grasp.penetration import MeshDistanceField
from mgdrake.grasp.pregrasp import ObjectContacts, PreGrasp
from mgdrake.grasp.provenance import ProcessStamp
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import SceneObject, TabletopScene

DEFAULT_CHECKPOINT_DIR = mgdrake.CHECKPOINTS_DIR / "diffusion"
METHOD = "diffusion"


class DiffusionSampler:
    """A loaded checkpoint that proposes pre-grasps.

    Args:
        checkpoint_dir: holds ``config.yaml`` and ``weights.safetensors``.
        ik: keypoint-IK settings.
        batch_size: samples denoised together (memory bound).

    Raises:
        CheckpointError: the checkpoint is missing or corrupt (the message says how to train
            one).
    """

    def __init__(self, checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR, *,
                 ik: KeypointIkConfig | None = None, batch_size: int = 256):
        self.checkpoint_dir = Path(checkpoint_dir)
        self.config, weights = LoadSamplerWeights(self.checkpoint_dir)
        self.hand = HandModel(dtype=torch.float64)
        self.representation = HandRepresentation(self.config.representation, self.hand)
        self.model = GraspDiffusionModel(self.config,
                                         token_shape=self.representation.token_shape)
        try:
            self.model.load_state_dict(weights)
        except RuntimeError as e:
            raise CheckpointError(f"{self.checkpoint_dir / WEIGHTS_NAME} does not fit its "
                                  f"config.yaml ({e}); {TrainHint(self.checkpoint_dir)}") from e
        self.model.eval().requires_grad_(False)
        self.schedule = NoiseSchedule(self.config.schedule).Respaced(
            self.config.schedule.sampling_steps)
        self.bank = ObjectPointBank(bank_size=self.config.point_bank_size,
                                    seed=self.config.point_cloud_seed)
        self.ik = ik or KeypointIkConfig()
        self.batch_size = int(batch_size)
        self.weights_sha256 = hashlib.sha256(
            (self.checkpoint_dir / WEIGHTS_NAME).read_bytes()).hexdigest()
        self._views: dict[str, tuple[torch.Tensor, ObjectViews]] = {}

    def _ObjectViews(self, specs) -> tuple[torch.Tensor, ObjectViews]:
        """The scene objects' (O, S, 3) banks and views (computed once per object)."""
        for spec in specs:
            key = ObjectKey(spec.name, spec.scale)
            if key not in self._views:
                points = self.bank.Stack([spec])
                self._views[key] = (points, MakeObjectViews(
                    points, config=self.config.encoder, length_scale=self.config.length_scale,
                    seed=self.config.point_cloud_seed))
        chosen = [self._views[ObjectKey(s.name, s.scale)] for s in specs]
        views = ObjectViews(
            subsets=torch.cat([v.subsets for _, v in chosen]),
            groups=[tuple(torch.cat([v.groups[level][k] for _, v in chosen]) for k in range(2))
                    for level in range(len(chosen[0][1].groups))])
        return torch.cat([p for p, _ in chosen]), views

    def sample(self, scene: TabletopScene, n: int, palm_direction=None, seed: int = 0, *,
               palm_spread_deg: float = 0.0) -> list[PreGrasp]:
        """``n`` candidate pre-grasps for ``scene`` (see the module docstring).

        Args:
            scene: the objects and their poses.
            n: how many.
            palm_direction: the desired palm direction in the world (2- or 3-vector, only its
                horizontal projection counts), or None for random directions.
            seed: the random seed; the same seed gives the same pre-grasps.
            palm_spread_deg: with a palm direction, each sample's direction is drawn
                uniformly within this many degrees of it (0: all exactly along it).

        Returns:
            n PreGrasp records, in sampling order.

        Raises:
            DiffusionError: too many objects, n < 1, or a vertical palm direction.
        """
        start = time.perf_counter()
        specs = scene.Specs()
        O = len(specs)
        if not 1 <= O <= self.config.denoiser.max_objects:
            raise DiffusionError(f"the model takes 1 to {self.config.denoiser.max_objects} "
                                 f"objects, the scene has {O}")
        if n < 1:
            raise DiffusionError(f"n must be at least 1, got {n}")
        rng = np.random.default_rng(seed)
        generator = torch.Generator().manual_seed(int(seed))
        if palm_direction is None:
            yaw = rng.uniform(-np.pi, np.pi, n)
        else:
            try:
                yaw = np.full(n, DirectionYaw(palm_direction))
            except ValueError as e:
                raise DiffusionError(str(e)) from e
            if palm_spread_deg > 0:  # (no draw at 0: the samples stay as they were)
                yaw = yaw + np.radians(palm_spread_deg) * rng.uniform(-1.0, 1.0, n)
        X_WO = np.stack([o.X_WO.GetAsMatrix4() for o in scene.objects])
        X_WC = CanonicalFrames(SceneCentre(np.broadcast_to(X_WO[:, :3, 3], (n, O, 3))), yaw)
        X_CO = torch.as_tensor(Inverse(X_WC)[:, None] @ X_WO[None], dtype=torch.float32)
        bank, views = self._ObjectViews(specs)
        view_index = torch.randint(0, views.num_views, (n, O), generator=generator)
        slots = torch.arange(O)
        hands = []
        for chunk in torch.arange(n).split(self.batch_size):
            B = len(chunk)
            subset, groups = SelectViews(views, slots.expand(B, O), view_index[chunk])
            points = CloudsInFrame(bank, slots.expand(B, O), X_CO[chunk], subset)
            mask = torch.ones(B, O, dtype=torch.bool)
            surface = (ObjectSurfaces.FromBank(bank, slots.expand(B, O), X_CO[chunk],
                                               trees=True)
                       if self.config.denoiser.surface_features else None)
            with torch.no_grad():
                condition = self.model.EncodeObjects(points, mask, groups, surface)
                z = Sample(lambda x, t: self.model(x, t, condition), self.schedule,
                           (B, self.representation.dim), generator)
            hands.append(self.representation.Decode(self.model.normaliser.Denormalise(z),
                                                    ik=self.ik))
        R_CH = torch.cat([h.R_CH for h in hands]).numpy()
        p_CH = torch.cat([h.p_CH for h in hands]).numpy()
        q = torch.cat([h.q for h in hands])
        keypoint_error = torch.cat([h.keypoint_error for h in hands]).numpy()
        X_CH = np.tile(np.eye(4), (n, 1, 1))
        X_CH[:, :3, :3], X_CH[:, :3, 3] = R_CH, p_CH
        X_WH = X_WC @ X_CH
        fields = [MeshDistanceField(s.LoadMesh().apply_transform(X)) for s, X in
                  zip(specs, X_WO)]
        index, _, distance = NearestContacts(
            self.hand, torch.as_tensor(X_WH[:, :3, :3]), torch.as_tensor(X_WH[:, :3, 3]), q,
            fields, num_contacts=self.config.num_contacts)
        seconds = time.perf_counter() - start
        return self._Records(scene, PoseVectors(X_WH), q.numpy(), index, distance,
                             keypoint_error, seed=seed, seconds=seconds)

    def _Records(self, scene, X_WH7, q, index, distance, keypoint_error, *, seed: int,
                 seconds: float) -> list[PreGrasp]:
        candidates = self.hand.contact_candidates_L
        model_hash, code_version = ProcessStamp()
        provenance = {"method": METHOD, "seed": str(seed),
                      "checkpoint": str(self.checkpoint_dir),
                      "weights_sha256": self.weights_sha256,
                      "representation": self.config.representation,
                      "model_hash": model_hash, "code_version": code_version,
                      "batch_seconds": f"{seconds:.3f}", "batch_size": str(len(q))}
        out = []
        for i in range(len(q)):
            contacts = [ObjectContacts(links=[candidates.link[c] for c in index[i, o]],
                                       p_L=candidates.p_L[index[i, o]].tolist())
                        for o in range(index.shape[1])]
            objects = [SceneObject(name=o.name, translation=list(o.translation),
                                   quaternion_wxyz=list(o.quaternion_wxyz), scale=o.scale,
                                   target_size=o.target_size) for o in scene.objects]
            out.append(PreGrasp(
                scene=TabletopScene(objects=objects, seed=scene.seed),
                palm_translation=X_WH7[i, :3].tolist(),
                palm_quaternion_wxyz=X_WH7[i, 3:].tolist(), q=q[i].tolist(),
                contacts=contacts, energies={},
                metrics={"ik_keypoint_error_mm": float(1000 * keypoint_error[i]),
                         "contact_distance_mm": float(1000 * np.abs(distance[i]).max())},
                provenance=dict(provenance, index=str(i))).Validate())
        return out


@lru_cache(maxsize=4)
def _CachedSampler(checkpoint_dir: str) -> DiffusionSampler:
    return DiffusionSampler(Path(checkpoint_dir))


def sample(scene: TabletopScene, n: int, palm_direction=None, seed: int = 0, *,
           checkpoint_dir: Path = DEFAULT_CHECKPOINT_DIR) -> list[PreGrasp]:
    """``DiffusionSampler(checkpoint_dir).sample(...)`` with the loaded sampler cached.

    Raises:
        CheckpointError: no usable checkpoint in ``checkpoint_dir``.
    """
    return _CachedSampler(str(Path(checkpoint_dir).resolve())).sample(
        scene, n, palm_direction=palm_direction, seed=seed)
