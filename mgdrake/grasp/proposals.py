"""DFC proposals: the accepted grasps of one synthesis batch, measured exactly, as PreGrasps.

``SynthesizePreGrasps`` is the proposal path (a scene in, ``PreGrasp`` records out) of the
main job, the evaluations and the ``diffusion+dfc`` sampler; it never touches the dataset
store. ``MeasureAccepted`` is the step both this path and the dataset's synthesis tasks
(``mgdrake.dataset.synthesis_tasks``, which store the same records as shards) share.
"""

from dataclasses import dataclass, field

import numpy as np
import torch
from pydrake.all import RotationMatrix

from mgdrake.grasp.energy import GraspObjects, RolledContacts
from mgdrake.grasp.metrics import GraspMetrics
from mgdrake.grasp.pregrasp import PreGrasp, PreGraspsFromBatch
from mgdrake.grasp.provenance import MakeProvenance, ProvenanceValue
from mgdrake.grasp.synthesis import (
    InitialGrasps,
    SynthesisConfig,
    SynthesisResult,
    Synthesize,
)
from mgdrake.hand.hand_model import HandModel
from mgdrake.scene import TabletopScene

# mm: the exact penetration above which an accepted grasp is dropped (see MeasureAccepted). Of
# the first 2471 Grasp'Em grasps, 8 exceeded 2 mm and 3 exceeded 3 mm (median 0.50, p99 1.5).
MAX_EXACT_PN_MM = 3.0


@dataclass
class AcceptedGrasps:
    """N accepted grasps on the same O objects, K contacts each, as arrays.

    The fields, shapes and units are those of the dataset's ``GraspBatch`` (poses
    [x, y, z, qw, qx, qy, qz], contacts in their links' frames), so ``PreGraspsFromBatch``
    reads either and a shard is ``GraspBatch(**vars(accepted))``; unlike a ``GraspBatch``
    this is not validated or converted, since nothing here is read back from disk.
    """

    object_names: list[str]
    object_scales: np.ndarray  # (O,)
    X_WO: np.ndarray  # (N, O, 7)
    X_WH: np.ndarray  # (N, 7)
    q: np.ndarray  # (N, 22)
    contact_link: np.ndarray  # (N, O, K) indices into HandModel.link_names
    contact_p_L: np.ndarray  # (N, O, K, 3)
    contact_candidate: np.ndarray  # (N, O, K)
    energies: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N,)
    metrics: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N,)
    provenance: dict[str, ProvenanceValue] = field(default_factory=dict)

    @property
    def num_objects(self) -> int:
        """O, the number of objects."""
        return len(self.object_names)

    def __len__(self) -> int:
        return int(self.X_WH.shape[0])


def _Pose7(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(N, 3, 3), (N, 3) -> (N, 7) poses [x, y, z, qw, qx, qy, qz]."""
    quaternions = [RotationMatrix(r).ToQuaternion() for r in R]
    wxyz = np.array([[x.w(), x.x(), x.y(), x.z()] for x in quaternions]).reshape(-1, 4)
    return np.concatenate([np.asarray(p).reshape(-1, 3), wxyz], axis=1)


def MeasureAccepted(hand: HandModel, objects: GraspObjects, scene: TabletopScene,
                    result: SynthesisResult, provenance: dict, *,
                    max_pn_mm: float = MAX_EXACT_PN_MM, ddg_q1: bool = False) -> AcceptedGrasps:
    """The accepted grasps of a synthesis result, measured exactly.

    Contacts are stored where they touch (rolled on their capsules, ``RolledContacts``), in
    the frames of their links. Grasps that pass the energy filters but whose exact
    penetration (``penetration.PN_mm``) exceeds ``max_pn_mm`` are dropped: the energies sample
    the hand's surface, and thin parts of an object can slip between the samples (a bulb
    grasp with an exact PN of 14 mm passed them). The provenance counts them under
    ``"rejected_exact_pn"``.

    Args:
        hand: the hand model synthesis used.
        objects: the scene's objects as synthesis saw them.
        scene: the scene (names, scales, poses).
        result: what ``Synthesize`` returned.
        provenance: the batch's provenance (``MakeProvenance``).
        max_pn_mm: the largest exact penetration kept [mm].
        ddg_q1: also measure Liu et al.'s Q1 (``Q1_ddg``, 25-50 ms per grasp and object):
            the dataset's shards keep it; the main job's proposals leave it to the program,
            which measures it on what it refines.

    Returns:
        The kept grasps with metrics ``Q1``, ``PN_mm`` and ``contact_ratio`` and the
        synthesis energies.
    """
    specs = scene.Specs()
    X_WO = [o.X_WO for o in scene.objects]
    keep = result.accepted.nonzero().flatten()
    R, p, q = (result.R_WH[keep].double().numpy(), result.p_WH[keep].double().numpy(),
               result.q[keep].double().numpy())
    contacts = result.contact_index[keep].numpy()
    N, O, K = contacts.shape
    candidates = hand.contact_candidates_L
    link_index = np.array([hand.kinematics.link_index[l] for l in candidates.link])
    contact_p_L = np.zeros((N, O, K, 3))
    kept = ("Q1", "PN_mm", "contact_ratio") + (("Q1_ddg",) if ddg_q1 else ())
    if N:
        with torch.no_grad():
            R_WL, p_WL = hand.LinkPoses(result.R_WH[keep], result.p_WH[keep], result.q[keep])
            x = RolledContacts(hand, objects, R_WL, p_WL, result.contact_index[keep])[0]
            links = torch.as_tensor(link_index[contacts])
            rows = torch.arange(N)[:, None, None]
            contact_p_L = torch.einsum("nokji,nokj->noki", R_WL[rows, links],
                                       x - p_WL[rows, links]).double().numpy()
        # The shards keep Q1, PN, the contact ratio and, with ddg_q1, Q1_ddg
        # (benchmarks/measure_dataset.py measures Q1_paper from the records).
        metrics = GraspMetrics(hand, R, p, q, x.double().numpy(), specs, X_WO, paper_q1=False,
                               ddg_q1=ddg_q1)
    else:
        metrics = {k: np.zeros(0) for k in kept}
    ok = np.asarray(metrics["PN_mm"], float) <= max_pn_mm
    provenance = dict(provenance, rejected_exact_pn=int((~ok).sum()))
    keep = keep[torch.as_tensor(ok)]
    R, p, q, contacts, contact_p_L = R[ok], p[ok], q[ok], contacts[ok], contact_p_L[ok]
    metrics = {k: np.asarray(metrics[k], float)[ok] for k in kept}
    N = len(keep)
    object_pose = _Pose7(np.stack([X.rotation().matrix() for X in X_WO]),
                         np.stack([X.translation() for X in X_WO]))
    return AcceptedGrasps(
        object_names=[o.name for o in scene.objects],
        object_scales=np.array([s.scale for s in specs]),
        X_WO=np.broadcast_to(object_pose, (N, O, 7)).copy(),
        X_WH=_Pose7(R, p),
        q=q,
        contact_link=link_index[contacts],
        contact_p_L=contact_p_L,
        contact_candidate=contacts,
        energies={k: v[keep].double().numpy() for k, v in result.energies.items()},
        metrics=metrics,
        provenance=provenance,
    )


def SynthesizePreGrasps(hand: HandModel, scene: TabletopScene, *, seed: int,
                        config: SynthesisConfig, method: str, task_key: str,
                        initial: InitialGrasps | None = None) -> list[PreGrasp]:
    """One synthesis batch on a scene, as the accepted grasps' PreGrasp records.

    Args:
        hand: the hand model.
        scene: the objects and their poses.
        seed: the synthesis seed.
        config: the synthesis settings (``config.batch_size`` chains unless ``initial``).
        method: the provenance's method (e.g. "dfc").
        task_key: the provenance's task key.
        initial: the chains' starting grasps (``Synthesize``), or None to draw them.

    Returns:
        The accepted grasps, measured exactly (``MeasureAccepted``).
    """
    objects = GraspObjects(scene.Specs(), [o.X_WO for o in scene.objects])
    result = Synthesize(hand, objects, seed=seed, config=config, initial=initial)
    accepted = MeasureAccepted(hand, objects, scene, result, MakeProvenance(
        method, seed, task_key, raw=int(len(result.accepted))))
    return PreGraspsFromBatch(accepted, hand.link_names)
