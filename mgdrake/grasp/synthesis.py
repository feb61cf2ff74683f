"""DFC grasp synthesis: annealed Metropolis-adjusted Langevin with contact switching.

Paper Sec. II-A (after Liu et al.'s Differentiable Force Closure). A batch of hand states
— palm position, 6-D rotation and the 18 independent finger joints — starts with the palm
facing the objects from above or the side, and each object gets ``contacts_per_object``
contact candidates. Every step proposes a preconditioned Langevin move of the continuous
state (RMSProp-normalised gradient plus Gaussian noise) together with, at random, a new
candidate in one contact slot per object, and accepts it by the Metropolis rule at an
annealed temperature. A short Adam refinement follows, and the filters keep the grasps
whose force closure, contact distance and penetrations pass the thresholds.

The chains may instead start from given grasps (``InitialGrasps``, e.g. the diffusion
sampler's: the ``diffusion+dfc`` sampler), which then only need to be brought into force
closure and contact.

The energies are ``mgdrake.grasp.energy.GraspEnergy``; everything is seeded.
"""

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from mgdrake.errors import MgdrakeError
from mgdrake.grasp.energy import EnergyWeights, GraspEnergy, GraspObjects
from mgdrake.hand.hand_model import HandModel
from mgdrake.hand.rotation import MatrixFromRot6d


class SynthesisError(MgdrakeError, ValueError):
    """A synthesis request cannot be run (bad objects, budget or configuration)."""


@dataclass
class SynthesisConfig:
    """Parameters of the annealed Langevin synthesis (defaults tuned on this CPU).

    Attributes:
        batch_size: parallel chains.
        contacts_per_object: contact points per object (>= 3 for force closure).
        langevin_steps: annealed MALA steps.
        refine_steps: Adam steps of the refinement stage.
        step_translation: initial Langevin step of the palm position [m].
        step_rotation: initial step of the 6-D rotation parameters.
        step_joints: initial step of the finger joints [rad].
        step_decay, step_decay_every: the step shrinks by ``step_decay`` every so many steps.
        temperature, temperature_decay, temperature_decay_every: the annealing schedule.
        noise_scale: Langevin noise as a fraction of the step.
        switch_probability: per step and object, the chance to re-draw one contact slot.
        near_candidates: initial contacts and switches draw from this many candidates
            nearest to the object (the release draws uniformly from all candidates).
        max_tilt_deg: the palm normal starts within this angle of straight down.
        finger_direction: if given, [x, y]: the fingers start pointing this way in the
            horizontal plane (within ``finger_spread_deg``), e.g. away from an arm's base so
            that the arm can reach the grasps; None: any direction (the dataset's default).
        finger_spread_deg: half-width of the fingers' initial direction range [deg].
        standoff: initial gap between the palm and the objects' bounding sphere [m].
        refine_lr: Adam learning rate of the refinement.
        weights: energy weights of the Langevin stage (``EnergyWeights``; its
            ``q1_torque_length`` and ``wrench_margin`` options align the force-closure
            energy with Q1, off by default: see ``benchmarks/RESULTS.md``).
        refine_weights: energy weights of the refinement (contact distance weighted up).
        max_spread: objects spanning more than this [m] cannot share one hand.
        accept_force_closure: filter threshold on the force-closure error.
        accept_contact_distance: max over objects of the mean |distance| of its contacts [m].
        accept_penetration: deepest penetration of a capsule or box into any object [m].
        accept_self_penetration: max self-penetration [m].
        accept_table: max penetration into the table [m].
    """

    batch_size: int = 256
    contacts_per_object: int = 3
    langevin_steps: int = 1000
    refine_steps: int = 200
    step_translation: float = 0.004
    step_rotation: float = 0.03
    step_joints: float = 0.04
    step_decay: float = 0.95
    step_decay_every: int = 25
    temperature: float = 8.0
    temperature_decay: float = 0.95
    temperature_decay_every: int = 10
    noise_scale: float = 0.3
    switch_probability: float = 0.25
    near_candidates: int = 16
    max_tilt_deg: float = 60.0
    finger_direction: list[float] | None = None
    finger_spread_deg: float = 60.0
    standoff: float = 0.01
    refine_lr: float = 0.002
    weights: EnergyWeights = field(default_factory=lambda: EnergyWeights(contact_distance=30.0))
    refine_weights: EnergyWeights = field(
        default_factory=lambda: EnergyWeights(contact_distance=100.0))
    max_spread: float = 0.18
    accept_force_closure: float = 0.5
    accept_contact_distance: float = 0.002
    accept_penetration: float = 0.001
    accept_self_penetration: float = 0.001
    accept_table: float = 0.001


@dataclass
class SynthesisResult:
    """A batch of synthesised grasps (all chains) and which ones passed the filters."""

    R_WH: torch.Tensor  # (B, 3, 3)
    p_WH: torch.Tensor  # (B, 3)
    q: torch.Tensor  # (B, 22), coupled
    contact_index: torch.Tensor  # (B, O, K) contact-candidate indices
    energies: dict[str, torch.Tensor]  # each (B,)
    accepted: torch.Tensor  # (B,) bool
    seconds: float


@dataclass
class InitialGrasps:
    """Chain starting points given instead of drawn (e.g. diffusion samples)."""

    R_WH: torch.Tensor  # (B, 3, 3)
    p_WH: torch.Tensor  # (B, 3)
    q: torch.Tensor  # (B, 22)


def _InitialStates(hand: HandModel, objects: GraspObjects, config: SynthesisConfig,
                   generator: torch.Generator):
    """Palm poses facing the objects from above or the side, pre-shaped fingers, contacts."""
    B = config.batch_size
    dtype = hand.dtype
    centre = objects.com_W.mean(0)
    radius = (objects.com_W - centre).norm(dim=-1).max() + objects.extent.max() / 2

    def U(*shape):
        return torch.rand(*shape, generator=generator, dtype=dtype)

    # Palm normal d (from the palm toward the objects): tilted from straight down.
    tilt = torch.deg2rad(torch.tensor(config.max_tilt_deg, dtype=dtype)) * torch.sqrt(U(B))
    azimuth = 2 * np.pi * U(B)
    d = torch.stack([torch.sin(tilt) * torch.cos(azimuth), torch.sin(tilt) * torch.sin(azimuth),
                     -torch.cos(tilt)], -1)
    # Fingers (palm +z) perpendicular to d, at a random yaw about it.
    helper = torch.where(d[:, 2:3].abs() < 0.9, torch.tensor([0.0, 0.0, 1.0], dtype=dtype),
                         torch.tensor([1.0, 0.0, 0.0], dtype=dtype))
    u = torch.linalg.cross(d, helper)
    u = u / u.norm(dim=-1, keepdim=True)
    v = torch.linalg.cross(d, u)
    yaw = 2 * np.pi * U(B, 1)
    z_P = torch.cos(yaw) * u + torch.sin(yaw) * v
    if config.finger_direction is not None:
        # The finger axis perpendicular to d whose horizontal heading is the drawn one:
        # h + c e_z with c = -(h . d) / d_z (d_z <= -cos(max_tilt), so well defined).
        heading = (np.arctan2(config.finger_direction[1], config.finger_direction[0])
                   + np.radians(config.finger_spread_deg) * (2 * U(B) - 1))
        h = torch.stack([torch.cos(heading), torch.sin(heading), torch.zeros_like(heading)], -1)
        steep = d[:, 2:3].abs() > 0.2
        c = -(h * d).sum(-1, keepdim=True) / torch.where(steep, d[:, 2:3], torch.ones_like(
            d[:, 2:3]))
        f = h + c * torch.tensor([0.0, 0.0, 1.0], dtype=dtype)
        z_P = torch.where(steep, f / f.norm(dim=-1, keepdim=True), z_P)
    y_P = -d  # the palm normal is -y of the palm frame
    x_P = torch.linalg.cross(y_P, z_P)
    R = torch.stack([x_P, y_P, z_P], dim=-1)
    # Put the point between fingers and thumb over the objects, backed off by the standoff.
    p_grasp_P = torch.tensor([0.01, -0.03, 0.06], dtype=dtype)
    jitter = (U(B, 3) - 0.5) * 0.02
    target = centre + jitter - d * (radius * 0.5 + config.standoff)
    p = target - (R @ p_grasp_P)
    p[:, 2] = p[:, 2].clamp_min(0.02)
    # Fingers slightly flexed, spread joints near the middle of their range.
    lo, hi = hand.Actuated(hand.lower[None])[0], hand.Actuated(hand.upper[None])[0]
    symmetric = (lo + hi).abs() < 0.2 * (hi - lo)
    mean = torch.where(symmetric, (lo + hi) / 2, lo + 0.2 * (hi - lo))
    q18 = (mean + 0.1 * (hi - lo) * torch.randn(B, len(lo), generator=generator, dtype=dtype))
    q18 = torch.maximum(torch.minimum(q18, hi), lo)
    r6 = R[:, :, :2].transpose(1, 2).reshape(B, 6)
    return p, r6, q18, _InitialContacts(hand, objects, (p, r6, q18), config, generator)


def _GivenStates(hand: HandModel, objects: GraspObjects, config: SynthesisConfig,
                 generator: torch.Generator, initial: InitialGrasps):
    """The given grasps as chain states (fingers re-coupled and clamped), with contacts."""
    t = hand._t
    R, p = t(initial.R_WH), t(initial.p_WH)
    q18 = hand.Actuated(hand.ClampToLimits(hand.ApplyCoupling(t(initial.q))))
    r6 = R[:, :, :2].transpose(1, 2).reshape(len(R), 6)
    return p, r6, q18, _InitialContacts(hand, objects, (p, r6, q18), config, generator)


def _InitialContacts(hand: HandModel, objects: GraspObjects, state, config: SynthesisConfig,
                     generator: torch.Generator) -> torch.Tensor:
    """(B, O, K) distinct contacts, each a random candidate among those nearest its object."""
    B = len(state[0])
    near = _NearestCandidates(hand, objects, state, config.near_candidates)
    contacts = torch.empty(B, len(objects), config.contacts_per_object, dtype=torch.long)
    taken = torch.zeros(B, len(hand.contact_candidates_L), dtype=torch.bool)
    rows = torch.arange(B)
    for k in range(config.contacts_per_object):
        for o in range(len(objects)):
            # A random free candidate among those nearest to object o.
            scores = torch.rand(B, near.shape[2], generator=generator)
            scores[taken.gather(1, near[:, o])] = 2.0
            pick = near[:, o].gather(1, scores.argmin(1, keepdim=True))[:, 0]
            contacts[:, o, k] = pick
            taken[rows, pick] = True
    return contacts


def _NearestCandidates(hand: HandModel, objects: GraspObjects, state, n: int) -> torch.Tensor:
    """(B, O, n) indices of the n contact candidates closest to each object's surface."""
    p, r6, q18 = state
    with torch.no_grad():
        R_WL, p_WL = hand.LinkPoses(MatrixFromRot6d(r6), p, hand.ExpandActuated(q18))
        c = hand.TransformPoints(R_WL, p_WL, hand.contact_centres_L)
        r = hand._t(hand.contact_centres_L.radius)
        d = torch.stack([(objects.SignedDistance(o, c) - r).abs() for o in range(len(objects))],
                        1)
    return d.topk(n, dim=2, largest=False).indices


def _SnapContacts(hand, objects, state, contacts, config):
    """Per grasp, the nearest distinct candidates per object, where that lowers the energy.

    The chain ends with the contacts it happened to hold at its last accepted switch; the
    candidates already nearest the surfaces often balance as well and touch sooner.
    """
    B, O, K = contacts.shape
    with torch.no_grad():
        near = _NearestCandidates(hand, objects, state, O * K + K)
        snapped = torch.empty_like(contacts)
        taken = torch.zeros(B, len(hand.contact_candidates_L), dtype=torch.bool)
        rows = torch.arange(B)
        for o in range(O):
            for k in range(K):
                free = ~taken.gather(1, near[:, o])
                first = free.float().argmax(1, keepdim=True)  # nearest free candidate
                pick = near[:, o].gather(1, first)[:, 0]
                snapped[:, o, k] = pick
                taken[rows, pick] = True
        before = _Energy(hand, objects, state, contacts, config.refine_weights)["total"]
        after = _Energy(hand, objects, state, snapped, config.refine_weights)["total"]
    return torch.where((after < before)[:, None, None], snapped, contacts)


def _Energy(hand, objects, state, contacts, weights):
    p, r6, q18 = state
    q = hand.ExpandActuated(q18)
    return GraspEnergy(hand, objects, MatrixFromRot6d(r6), p, q, contacts, weights)


def Synthesize(hand: HandModel, objects: GraspObjects, *, seed: int,
               config: SynthesisConfig = SynthesisConfig(),
               progress: Callable[[int, torch.Tensor], None] | None = None,
               initial: InitialGrasps | None = None) -> SynthesisResult:
    """Runs annealed MALA with contact switching, then the refinement, then the filters.

    Args:
        hand: the hand model (its dtype/device are used throughout).
        objects: the scene's objects (1 or more).
        seed: random seed; the same seed gives the same grasps on the same machine.
        config: the parameters.
        progress: called after every step with the step number (Langevin steps first, then
            refinement steps) and the current (B,) total energies.
        initial: the chains' starting grasps (then the batch is their number, not
            ``config.batch_size``); None draws them (palm facing the objects, see
            ``_InitialStates``). Contacts are drawn near the objects either way.

    Returns:
        Every chain's final grasp, its energies and whether it passed the filters.
    """
    if len(objects) < 1:
        raise SynthesisError("synthesis needs at least one object")
    if config.contacts_per_object < 3:
        raise SynthesisError("force closure needs at least 3 contacts per object")
    if len(objects) * config.contacts_per_object > len(hand.contact_candidates_L):
        raise SynthesisError(f"{len(objects)} objects x {config.contacts_per_object} contacts "
                             f"exceed the hand's {len(hand.contact_candidates_L)} candidates")
    spread = max(((objects.com_W[i] - objects.com_W[j]).norm()
                  + (objects.extent[i] + objects.extent[j]) / 2).item()
                 for i in range(len(objects)) for j in range(len(objects)))
    if spread > config.max_spread:
        raise SynthesisError(f"objects {objects.names} are too far apart to share one hand: "
                             f"they span {spread * 100:.1f} cm, the hand at most "
                             f"{config.max_spread * 100:.1f} cm")
    start = time.perf_counter()
    generator = torch.Generator().manual_seed(seed)
    if initial is None:
        p, r6, q18, contacts = _InitialStates(hand, objects, config, generator)
    else:
        p, r6, q18, contacts = _GivenStates(hand, objects, config, generator, initial)
    state = [p, r6, q18]
    steps = [config.step_translation, config.step_rotation, config.step_joints]
    ema = [torch.zeros_like(x[0]) for x in state]
    B, O, K = contacts.shape

    def EnergyAndGrad(s, c):
        s = [x.detach().requires_grad_(True) for x in s]
        e = _Energy(hand, objects, s, c, config.weights)
        grads = torch.autograd.grad(e["total"].sum(), s)
        return e["total"].detach(), [g.detach() for g in grads]

    energy, grads = EnergyAndGrad(state, contacts)
    for t in range(config.langevin_steps):
        decay = config.step_decay ** (t // config.step_decay_every)
        temperature = config.temperature * config.temperature_decay ** (
            t // config.temperature_decay_every)
        proposal = []
        for i, (x, g) in enumerate(zip(state, grads)):
            ema[i] = 0.98 * ema[i] + 0.02 * (g * g).mean(0)
            step = steps[i] * decay
            scaled = g / (ema[i].sqrt() + 1e-8)
            noise = torch.randn(x.shape, generator=generator, dtype=x.dtype)
            proposal.append(x - step * scaled + config.noise_scale * step * noise)
        new_contacts = contacts.clone()
        switch = torch.rand(B, O, generator=generator) < config.switch_probability
        if switch.any():
            # Informed proposals: a candidate among those currently nearest to the object
            # (looked up only for the chains that switch; the others keep zeros, unused).
            switching = switch.any(1)
            near = torch.zeros(B, O, config.near_candidates, dtype=torch.long)
            near[switching] = _NearestCandidates(hand, objects, [x[switching] for x in proposal],
                                                 config.near_candidates)
            slot = torch.randint(0, K, (B, O), generator=generator)
            choice = torch.randint(0, config.near_candidates, (B, O, 1), generator=generator)
            fresh = near.gather(2, choice)[..., 0]
            rows = torch.arange(B)
            for o in range(O):
                # A candidate touches one object at one slot: skip switches onto used ones.
                used = (new_contacts.flatten(1) == fresh[:, o:o + 1]).any(1)
                go = switch[:, o] & ~used
                new_contacts[rows[go], o, slot[go, o]] = fresh[go, o]
        new_energy, new_grads = EnergyAndGrad(proposal, new_contacts)
        accept = torch.rand(B, generator=generator, dtype=energy.dtype) < torch.exp(
            ((energy - new_energy) / temperature).clamp(max=0.0))
        a = accept[:, None]
        state = [torch.where(a, xn, x) for xn, x in zip(proposal, state)]
        grads = [torch.where(a, gn, g) for gn, g in zip(new_grads, grads)]
        contacts = torch.where(accept[:, None, None], new_contacts, contacts)
        energy = torch.where(accept, new_energy, energy)
        if progress is not None:
            progress(t, energy)

    contacts = _SnapContacts(hand, objects, state, contacts, config)
    # Refinement: Adam on the continuous state with the contact assignment fixed.
    params = [x.detach().clone().requires_grad_(True) for x in state]
    optimizer = torch.optim.Adam([{"params": [params[0]], "lr": config.refine_lr},
                                  {"params": [params[1]], "lr": 5 * config.refine_lr},
                                  {"params": [params[2]], "lr": 5 * config.refine_lr}])
    # Cosine-annealed steps: Adam's steps stay near the learning rate, so without the decay
    # contacts would hover a learning rate away from the surface.
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=max(config.refine_steps, 1), eta_min=0.0)
    for k in range(config.refine_steps):
        optimizer.zero_grad()
        e = _Energy(hand, objects, params, contacts, config.refine_weights)
        e["total"].sum().backward()
        optimizer.step()
        schedule.step()
        if progress is not None:
            progress(config.langevin_steps + k, e["total"].detach())
        with torch.no_grad():
            lo, hi = hand.Actuated(hand.lower[None]), hand.Actuated(hand.upper[None])
            params[2].copy_(torch.maximum(torch.minimum(params[2], hi), lo))
    with torch.no_grad():
        p, r6, q18 = (x.detach() for x in params)
        R, q = MatrixFromRot6d(r6), hand.ExpandActuated(q18)
        energies = GraspEnergy(hand, objects, R, p, q, contacts, config.refine_weights,
                               details=True)
    accepted = Accept(energies, config)
    return SynthesisResult(R, p, q, contacts, energies, accepted, time.perf_counter() - start)


def Accept(energies: dict[str, torch.Tensor], config: SynthesisConfig) -> torch.Tensor:
    """The filters: (B,) True where every threshold holds."""
    return ((energies["force_closure_max"] < config.accept_force_closure)
            & (energies["contact_distance_max"] < config.accept_contact_distance)
            & (energies["penetration_max"] < config.accept_penetration)
            & (energies["self_penetration_max"] < config.accept_self_penetration)
            & (energies["table_max"] < config.accept_table)
            & (energies["joint_limits"] <= 1e-6))
