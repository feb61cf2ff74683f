"""Writes the Drake model files of the ``shadow_hand_ur10e`` package.

The tables below transcribe the Shadow Dexterous Hand (the published tables,
read off the OpenAI MJCF) and the UR10e (its published standard DH parameters). This
script is the authoring tool: it writes the URDF files next to it, and from then on the
URDF files are the single source of truth. Drake parses them, and so does the torch
kinematics in ``mgdrake.hand`` — nothing at run time reads these tables.

Run it after editing a table, and commit its outputs:

    python models/shadow_hand_ur10e/generate_models.py
"""

import math
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

HERE = Path(__file__).resolve().parent
URDF_DIR = HERE / "urdf"

# The distal joint J0 follows the middle joint J1: q_J0 = COUPLING_RATIO * q_J1. The MJCF
# tendon allows q_J0 = 1.1418 q_J1 +- 0.142 rad; we use the Shadow Hand's nominal 1:1
# coupling, which lies inside that band for q_J1 <= 1 rad and keeps both joints within
# their common [0, pi/2] range over the whole J1 range.
COUPLING_RATIO = 1.0

# Hand contact material: MJCF friction 1.0. Point-contact parameters as measured here (docs/ARCHITECTURE.md).
HAND_FRICTION = 1.0
POINT_STIFFNESS = 2.0e4
HUNT_CROSSLEY = 5.0
TABLE_FRICTION = 0.5


@dataclass
class Geom:
    """A collision (and visual) primitive in its link frame; capsules lie along the local z."""

    kind: str  # "capsule" | "box"
    size: tuple  # capsule: (radius, half_length); box: half extents (hx, hy, hz)
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    name: str = ""


@dataclass
class HandLink:
    name: str
    parent: str | None
    xyz: tuple
    quat_wxyz: tuple
    joint: str | None
    axis: tuple | None
    limits: tuple | None
    damping: float
    armature: float
    kp: float | None  # None: not actuated (coupled distal joints)
    effort: float | None
    mass: float
    inertia: tuple
    geoms: list = field(default_factory=list)


_I_FINGER = (1e-5, 1e-5, 1e-5)
_I_PALM = (1e-3, 1e-3, 1e-3)


def _finger(prefix: str, knuckle_xyz: tuple, parent: str = "palm") -> list[HandLink]:
    """The four links of an FF/MF/RF/LF finger, from the knuckle out."""
    P = prefix.upper()
    return [
        HandLink(f"{prefix}knuckle", parent, knuckle_xyz, (1, 0, 0, 0), f"{P}J3", (0, 1, 0),
                 (-0.349, 0.349), 0.1, 0.001, 1.0, 0.9, 0.008, _I_FINGER),
        HandLink(f"{prefix}proximal", f"{prefix}knuckle", (0, 0, 0), (1, 0, 0, 0), f"{P}J2",
                 (1, 0, 0), (0.0, 1.571), 0.1, 0.001, 1.0, 0.9, 0.014, _I_FINGER,
                 [Geom("capsule", (0.01, 0.0225), (0, 0, 0.0225))]),
        HandLink(f"{prefix}middle", f"{prefix}proximal", (0, 0, 0.045), (1, 0, 0, 0), f"{P}J1",
                 (1, 0, 0), (0.0, 1.571), 0.1, 0.001, 1.0, 0.7245, 0.012, _I_FINGER,
                 [Geom("capsule", (0.00805, 0.0125), (0, 0, 0.0125))]),
        HandLink(f"{prefix}distal", f"{prefix}middle", (0, 0, 0.025), (1, 0, 0, 0), f"{P}J0",
                 (1, 0, 0), (0.0, 1.571), 0.1, 0.001, None, None, 0.010, _I_FINGER,
                 [Geom("capsule", (0.00705, 0.012), (0, 0, 0.012))]),
    ]


HAND_LINKS: list[HandLink] = [
    HandLink("forearm", None, (0, 0, 0), (1, 0, 0, 0), None, None, None, 0, 0, None, None,
             4.0, (0.0233, 0.0233, 0.005)),
    HandLink("wrist", "forearm", (0, 0, 0.256), (1, 0, 0, 0), "WRJ1", (0, 1, 0),
             (-0.489, 0.14), 0.5, 0.005, 5.0, 4.785, 0.3, _I_PALM,
             [Geom("capsule", (0.015, 0.01), (0, 0, 0), (math.pi / 2, 0, 0))]),
    HandLink("palm", "wrist", (0, 0, 0.034), (1, 0, 0, 0), "WRJ0", (1, 0, 0),
             (-0.698, 0.489), 0.5, 0.005, 5.0, 2.175, 0.3, _I_PALM,
             [Geom("box", (0.032, 0.0111, 0.049), (0.011, 0, 0.038), name="palm0"),
              Geom("box", (0.011, 0.0111, 0.025), (-0.032, 0, 0.014), name="palm1")]),
    *_finger("ff", (0.033, 0, 0.095)),
    *_finger("mf", (0.011, 0, 0.099)),
    *_finger("rf", (-0.011, 0, 0.095)),
    HandLink("lfmetacarpal", "palm", (-0.017, 0, 0.044), (1, 0, 0, 0), "LFJ4",
             (0.571, 0, 0.821), (0.0, 0.785), 0.1, 0.001, 1.0, 0.9, 0.075, _I_FINGER,
             [Geom("box", (0.0095, 0.0111, 0.025), (-0.0165, 0, 0.01))]),
    *_finger("lf", (-0.017, 0, 0.044), parent="lfmetacarpal"),
    HandLink("thbase", "palm", (0.034, -0.009, 0.029), (0.924, 0, 0.3825, 0), "THJ4",
             (0, 0, -1), (-1.047, 1.047), 0.1, 0.001, 1.0, 2.3722, 0.010, _I_FINGER),
    HandLink("thproximal", "thbase", (0, 0, 0), (1, 0, 0, 0), "THJ3", (1, 0, 0),
             (0.0, 1.222), 0.1, 0.001, 1.0, 1.45, 0.016, _I_FINGER,
             [Geom("capsule", (0.013, 0.019), (0, 0, 0.019))]),
    HandLink("thhub", "thproximal", (0, 0, 0.038), (1, 0, 0, 0), "THJ2", (1, 0, 0),
             (-0.209, 0.209), 0.1, 0.001, 1.0, 0.99, 0.002, _I_FINGER),
    HandLink("thmiddle", "thhub", (0, 0, 0), (1, 0, 0, 0), "THJ1", (0, 1, 0),
             (-0.524, 0.524), 0.1, 0.001, 1.0, 0.99, 0.016, _I_FINGER,
             [Geom("capsule", (0.011, 0.016), (0, 0, 0.016))]),
    HandLink("thdistal", "thmiddle", (0, 0, 0.032), (1, 0, 0, 0), "THJ0", (0, 1, 0),
             (-1.571, 0.0), 0.1, 0.001, 1.0, 0.81, 0.016, _I_FINGER,
             [Geom("capsule", (0.00918, 0.013), (0, 0, 0.013))]),
]
# The 4 kg forearm's centre of mass sits 0.29 m behind the wrist (docs/ARCHITECTURE.md), on its axis.
FOREARM_COM_Z = 0.256 - 0.29

# Fingertip frames: the far end of each distal capsule's axis plus its radius.
TIPS = {
    "fftip": ("ffdistal", 0.024 + 0.00705),
    "mftip": ("mfdistal", 0.024 + 0.00705),
    "rftip": ("rfdistal", 0.024 + 0.00705),
    "lftip": ("lfdistal", 0.024 + 0.00705),
    "thtip": ("thdistal", 0.026 + 0.00918),
}

# The 19 self-collision pairs the MJCF keeps (rfdistal-lfdistal was listed twice): every
# other pair of hand geometries is filtered.
SELF_COLLISION_PAIRS = [
    ("palm0", "thdistal"), ("ffproximal", "mfproximal"), ("ffproximal", "thdistal"),
    ("ffmiddle", "thdistal"), ("ffdistal", "mfdistal"), ("ffdistal", "thdistal"),
    ("mfproximal", "rfproximal"), ("mfproximal", "thdistal"), ("mfdistal", "rfdistal"),
    ("mfdistal", "lfdistal"), ("mfdistal", "thdistal"), ("rfproximal", "lfproximal"),
    ("rfmiddle", "lfmiddle"), ("rfmiddle", "lfdistal"), ("rfdistal", "lfmiddle"),
    ("rfdistal", "lfdistal"), ("rfdistal", "thdistal"), ("lfdistal", "thdistal"),
]

# UR10e standard DH (a, d, alpha), joint names, speed limits [rad/s], effort limits [N m],
# link masses [kg] and collision capsule radii [m].
UR10E_DH = [
    (0.0, 0.1807, math.pi / 2),
    (-0.6127, 0.0, 0.0),
    (-0.57155, 0.0, 0.0),
    (0.0, 0.17415, math.pi / 2),
    (0.0, 0.11985, -math.pi / 2),
    (0.0, 0.11655, 0.0),
]
UR10E_JOINTS = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                "wrist_1_joint", "wrist_2_joint", "wrist_3_joint"]
UR10E_LINKS = ["shoulder_link", "upper_arm_link", "forearm_link",
               "wrist_1_link", "wrist_2_link", "wrist_3_link"]
UR10E_SPEED = [math.radians(v) for v in (120, 120, 180, 180, 180, 180)]
UR10E_EFFORT = [330.0, 330.0, 150.0, 56.0, 56.0, 56.0]
UR10E_LIMITS = [2 * math.pi, 2 * math.pi, math.pi, 2 * math.pi, 2 * math.pi, 2 * math.pi]
UR10E_MASS = [7.369, 13.051, 3.989, 2.1, 1.98, 0.615]
UR10E_RADIUS = [0.075, 0.075, 0.06, 0.045, 0.045, 0.045]
# Position-servo gains for the arm's PD actuators. The real arm runs a stiff joint servo; these
# hold the palm (with the hand's wrist servos at their station gain) at 12-22 kN/m in its
# softest directions, like the floating hand's base (20 kN/m). A tenth of these gains held it
# at 1.2-2.3 kN/m, so a squeeze pushed the palm 1-5 mm off its pose and the objects out of
# the grasp (benchmarks/RESULTS.md, "A stiff arm"). The damping keeps each joint's damping
# ratio of those gains (scaled by sqrt(10)).
UR10E_KP = [40000.0, 40000.0, 20000.0, 5000.0, 5000.0, 5000.0]
UR10E_KD = [1265.0, 1265.0, 632.0, 95.0, 95.0, 95.0]

# Floating base: 3 prismatic + 3 revolute joints, PD actuated (gains measured here, critically
# damped for the 4.92 kg hand and its ~0.36 kg m^2 inertia about the palm).
BASE_JOINTS = [
    ("base_x", "prismatic", (1, 0, 0), 2.0e4, 627.0, 500.0),
    ("base_y", "prismatic", (0, 1, 0), 2.0e4, 627.0, 500.0),
    ("base_z", "prismatic", (0, 0, 1), 2.0e4, 627.0, 500.0),
    ("base_yaw", "revolute", (0, 0, 1), 300.0, 21.0, 100.0),
    ("base_pitch", "revolute", (0, 1, 0), 300.0, 21.0, 100.0),
    ("base_roll", "revolute", (1, 0, 0), 300.0, 21.0, 100.0),
]
# The base frame B relates to the palm frame P by a fixed rotation: x_B = z_P (fingers),
# y_B = x_P (thumb side), z_B = y_P (back of the hand). With all base joints at zero the
# palm faces down with the fingers along world +x, and the roll-pitch-yaw singularity sits
# at fingers pointing straight up or down, which tabletop grasps avoid.
R_PB = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def _fmt(v) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def _quat_to_rpy(q: tuple) -> tuple:
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return _matrix_to_rpy(R)


def _matrix_to_rpy(R: np.ndarray) -> tuple:
    pitch = -math.asin(max(-1.0, min(1.0, R[2, 0])))
    roll = math.atan2(R[2, 1], R[2, 2])
    yaw = math.atan2(R[1, 0], R[0, 0])
    return (roll, pitch, yaw)


def _inertial(mass: float, inertia: tuple, com=(0.0, 0.0, 0.0)) -> str:
    ixx, iyy, izz = inertia
    return (f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
            f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" izz="{izz:.9g}"/>'
            f'</inertial>\n')


def _shape(g: Geom) -> str:
    if g.kind == "capsule":
        r, h = g.size
        return f'<drake:capsule radius="{r:.9g}" length="{2 * h:.9g}"/>'
    return f'<box size="{_fmt([2 * s for s in g.size])}"/>'


def _proximity(friction: float, rigid_hydroelastic: bool = False) -> str:
    hydro = ('<drake:rigid_hydroelastic/><drake:mesh_resolution_hint value="0.05"/>'
             if rigid_hydroelastic else "")
    return ("<drake:proximity_properties>" + hydro +
            f'<drake:mu_dynamic value="{friction}"/><drake:mu_static value="{friction}"/>'
            f'<drake:point_contact_stiffness value="{POINT_STIFFNESS:.9g}"/>'
            f'<drake:hunt_crossley_dissipation value="{HUNT_CROSSLEY}"/>'
            "</drake:proximity_properties>")


def _geometry(g: Geom, name: str, rgba: str, friction: float, collide: bool = True,
              rigid_hydroelastic: bool = False) -> str:
    origin = f'<origin xyz="{_fmt(g.xyz)}" rpy="{_fmt(g.rpy)}"/>'
    out = (f'    <visual name={quoteattr(name + "_visual")}>{origin}<geometry>{_shape(g)}</geometry>'
           f'<material><color rgba="{rgba}"/></material></visual>\n')
    if collide:
        out += (f'    <collision name={quoteattr(name)}>{origin}<geometry>{_shape(g)}</geometry>'
                f'{_proximity(friction, rigid_hydroelastic)}</collision>\n')
    return out


def _transmission(joint: str, rotor_inertia: float, kp: float, kd: float) -> str:
    return (f'  <transmission name="{joint}_transmission"><type>transmission_interface/'
            f'SimpleTransmission</type><joint name="{joint}"><hardwareInterface>'
            f'PositionJointInterface</hardwareInterface></joint><actuator name="{joint}">'
            f'<drake:rotor_inertia value="{rotor_inertia:.9g}"/>'
            f'<drake:controller_gains p="{kp:.9g}" d="{kd:.9g}"/>'
            f'<mechanicalReduction>1</mechanicalReduction></actuator></transmission>\n')


def _collision_names() -> dict[str, str]:
    """Maps each hand collision geometry's name to its link."""
    names = {}
    for link in HAND_LINKS:
        for g in link.geoms:
            names[g.name or link.name] = link.name
    return names


def WriteShadowHandUrdf() -> str:
    """Returns the right Shadow Hand URDF, rooted at the forearm."""
    out = ['<?xml version="1.0"?>\n<!-- Generated by generate_models.py: edit the tables there, '
           'not this file. -->\n<robot name="shadow_hand_right" '
           'xmlns:drake="http://drake.mit.edu">\n']
    for link in HAND_LINKS:
        out.append(f'  <link name="{link.name}">\n')
        com = (0, 0, FOREARM_COM_Z) if link.name == "forearm" else (0, 0, 0)
        out.append(_inertial(link.mass, link.inertia, com))
        if link.name == "forearm":
            # Visual only: the forearm's collision is disabled because in a
            # palm-down tabletop pose its hull would hit the table.
            out.append(_geometry(Geom("capsule", (0.045, 0.1), (0, 0, 0.13)), "forearm",
                                 "0.25 0.25 0.25 1", HAND_FRICTION, collide=False))
        for g in link.geoms:
            name = g.name or link.name
            rgba = "0.2 0.2 0.2 1" if link.name in ("palm", "wrist") else "0.8 0.8 0.8 1"
            out.append(_geometry(g, name, rgba, HAND_FRICTION))
        out.append("  </link>\n")
    for link in HAND_LINKS:
        if link.joint is None:
            continue
        axis = np.asarray(link.axis, float)
        axis /= np.linalg.norm(axis)
        lo, hi = link.limits
        effort = link.effort if link.effort is not None else 0.0
        out.append(
            f'  <joint name="{link.joint}" type="revolute"><parent link="{link.parent}"/>'
            f'<child link="{link.name}"/><origin xyz="{_fmt(link.xyz)}" '
            f'rpy="{_fmt(_quat_to_rpy(link.quat_wxyz))}"/><axis xyz="{_fmt(axis)}"/>'
            f'<limit lower="{lo}" upper="{hi}" effort="{effort}" velocity="10"/>'
            f'<dynamics damping="{link.damping}"/>')
        if link.kp is None:
            # Drake turns <mimic> into a coupler constraint (SAP only).
            j1 = link.joint[:-1] + "1"
            out.append(f'<mimic joint="{j1}" multiplier="{COUPLING_RATIO}" offset="0"/>')
        out.append("</joint>\n")
    for link in HAND_LINKS:
        if link.kp is not None:
            out.append(_transmission(link.joint, link.armature, link.kp, 0.0))
    for tip, (link, z) in TIPS.items():
        out.append(f'  <frame name="{tip}" link="{link}" xyz="0 0 {z:.9g}" rpy="0 0 0"/>\n')
    # Self-collision filtering: one group per collision link; each ignores every group it
    # is not paired with in SELF_COLLISION_PAIRS (pairs are resolved per link, so the two
    # palm boxes form one group and palm1 inherits palm0's thdistal pair).
    geom_to_link = _collision_names()
    links = sorted(set(geom_to_link.values()), key=[l.name for l in HAND_LINKS].index)
    allowed = {frozenset((geom_to_link.get(a, a), geom_to_link.get(b, b)))
               for a, b in SELF_COLLISION_PAIRS}
    for a in links:
        ignored = [b for b in links if frozenset((a, b)) not in allowed]
        out.append(f'  <drake:collision_filter_group name="group_{a}">'
                   f'<drake:member link="{a}"/>')
        out.extend(f'<drake:ignored_collision_filter_group name="group_{b}"/>' for b in ignored)
        out.append("</drake:collision_filter_group>\n")
    out.append("</robot>\n")
    return "".join(out)


def WriteFloatingBaseUrdf() -> str:
    """Returns the 6-DoF PD-actuated base chain whose last link, ``base_link``, carries the hand."""
    out = ['<?xml version="1.0"?>\n<!-- Generated by generate_models.py. -->\n'
           '<robot name="floating_base" xmlns:drake="http://drake.mit.edu">\n'
           '  <link name="base_root"/>\n']
    names = ["base_root"] + [f"{j[0]}_link" for j in BASE_JOINTS[:-1]] + ["base_link"]
    for name in names[1:]:
        # Small masses keep the chain's mass matrix well conditioned without affecting the hand.
        out.append(f'  <link name="{name}">\n{_inertial(1e-3, (1e-6, 1e-6, 1e-6))}  </link>\n')
    for (joint, kind, axis, kp, kd, effort), parent, child in zip(BASE_JOINTS, names, names[1:]):
        limit = 2.0 if kind == "prismatic" else 4 * math.pi
        out.append(
            f'  <joint name="{joint}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{_fmt(axis)}"/>'
            f'<limit lower="{-limit}" upper="{limit}" effort="{effort}" velocity="10"/></joint>\n')
    for joint, _, _, kp, kd, _ in BASE_JOINTS:
        out.append(_transmission(joint, 0.0, kp, kd))
    out.append("</robot>\n")
    return "".join(out)


def _dh_transform(a: float, d: float, alpha: float) -> np.ndarray:
    """The fixed part Tz(d) Tx(a) Rx(alpha) of a standard DH link transform."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, d], [0, 0, 0, 1.0]])


def _segment_capsule(p: np.ndarray, radius: float) -> Geom:
    """A capsule from the link origin to point p (in the link frame)."""
    length = float(np.linalg.norm(p))
    z = p / length
    pitch = math.atan2(math.hypot(z[0], z[1]), z[2])
    yaw = math.atan2(z[1], z[0])
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]) @ \
        np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    return Geom("capsule", (radius, length / 2), tuple(p / 2), _matrix_to_rpy(R))


def WriteUr10eUrdf() -> str:
    """Returns the UR10e URDF built from its standard DH parameters, with a ``flange`` frame."""
    out = ['<?xml version="1.0"?>\n<!-- Generated by generate_models.py from the UR10e DH '
           'parameters. -->\n<robot name="ur10e" xmlns:drake="http://drake.mit.edu">\n'
           '  <link name="ur_base">\n', _inertial(4.0, (0.01, 0.01, 0.01)),
           _geometry(Geom("capsule", (0.075, 0.04), (0, 0, 0.05)), "ur_base", "0.3 0.4 0.6 1",
                     TABLE_FRICTION), "  </link>\n"]
    for i, (name, (a, d, alpha)) in enumerate(zip(UR10E_LINKS, UR10E_DH)):
        p = np.array([a, 0.0, d])
        m = UR10E_MASS[i]
        length = float(np.linalg.norm(p))
        r = UR10E_RADIUS[i]
        # Solid-cylinder inertia about the segment midpoint (axis roughly along the segment).
        i_perp = m * (3 * r * r + length * length) / 12
        out.append(f'  <link name="{name}">\n')
        out.append(_inertial(m, (i_perp, i_perp, i_perp), tuple(p / 2)))
        out.append(_geometry(_segment_capsule(p, r), name, "0.3 0.4 0.6 1", TABLE_FRICTION))
        out.append("  </link>\n")
    out.append('  <link name="flange"/>\n')
    parents = ["ur_base"] + UR10E_LINKS
    X_prev = np.eye(4)
    for i, joint in enumerate(UR10E_JOINTS):
        lim = UR10E_LIMITS[i]
        out.append(
            f'  <joint name="{joint}" type="revolute"><parent link="{parents[i]}"/>'
            f'<child link="{UR10E_LINKS[i]}"/><origin xyz="{_fmt(X_prev[:3, 3])}" '
            f'rpy="{_fmt(_matrix_to_rpy(X_prev[:3, :3]))}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{-lim:.9g}" upper="{lim:.9g}" effort="{UR10E_EFFORT[i]}" '
            f'velocity="{UR10E_SPEED[i]:.9g}"/><dynamics damping="1.0"/></joint>\n')
        X_prev = _dh_transform(*UR10E_DH[i])
    out.append(f'  <joint name="flange_joint" type="fixed"><parent link="wrist_3_link"/>'
               f'<child link="flange"/><origin xyz="{_fmt(X_prev[:3, 3])}" '
               f'rpy="{_fmt(_matrix_to_rpy(X_prev[:3, :3]))}"/></joint>\n')
    for i, joint in enumerate(UR10E_JOINTS):
        out.append(_transmission(joint, 0.0, UR10E_KP[i], UR10E_KD[i]))
    # The DH capsules only approximate the arm; arm self-collision is left to the planner's
    # joint limits, so filter every arm-arm pair.
    out.append('  <drake:collision_filter_group name="arm">')
    out.extend(f'<drake:member link="{l}"/>' for l in ["ur_base"] + UR10E_LINKS)
    out.append('<drake:ignored_collision_filter_group name="arm"/></drake:collision_filter_group>\n')
    out.append("</robot>\n")
    return "".join(out)


def WriteTableUrdf() -> str:
    """Returns a 1.2 m x 1.2 m table whose top face is at z = 0 in its own frame.

    The top is also rigid-hydroelastic, so a plant with ``hydroelastic_with_fallback`` and
    compliant objects (``AddObject(..., hydroelastic_modulus=...)``) can rest them on it;
    under the default point contact the tag is unused.
    """
    top = Geom("box", (0.6, 0.6, 0.025), (0, 0, -0.025))
    return ('<?xml version="1.0"?>\n<!-- Generated by generate_models.py. -->\n'
            '<robot name="table" xmlns:drake="http://drake.mit.edu">\n  <link name="table">\n'
            + _inertial(20.0, (1.0, 1.0, 1.0))
            + _geometry(top, "table_top", "0.55 0.45 0.35 1", TABLE_FRICTION,
                        rigid_hydroelastic=True)
            + "  </link>\n</robot>\n")


def _rpy_deg(R: np.ndarray) -> str:
    return ", ".join(f"{math.degrees(a):.9g}" for a in _matrix_to_rpy(R))


def WriteDirectives() -> dict[str, str]:
    """Returns the model directives that compose the scene variants."""
    # Palm in the forearm frame at zero wrist angles; the base carries the forearm such that
    # base_link coincides with the palm frame up to the fixed rotation R_PB.
    p_FP = np.array([0.0, 0.0, 0.256 + 0.034])
    R_BP = R_PB.T
    p_BF = R_BP @ (-p_FP)
    header = "# Generated by generate_models.py.\n"
    return {
        "table.dmd.yaml": header + """directives:
- add_model:
    name: table
    file: package://shadow_hand_ur10e/urdf/table.urdf
- add_weld:
    parent: world
    child: table::table
""",
        "floating_hand.dmd.yaml": header + f"""# (a) The Shadow Hand on a PD-actuated 6-DoF base, for synthesis and lifting.
directives:
- add_model:
    name: floating_base
    file: package://shadow_hand_ur10e/urdf/floating_base.urdf
- add_weld:
    parent: world
    child: floating_base::base_root
- add_model:
    name: shadow_hand
    file: package://shadow_hand_ur10e/urdf/shadow_hand_right.urdf
- add_weld:
    parent: floating_base::base_link
    child: shadow_hand::forearm
    X_PC:
      translation: [{_fmt(p_BF).replace(' ', ', ')}]
      rotation: !Rpy {{ deg: [{_rpy_deg(R_BP)}] }}
""",
        "ur10e_hand.dmd.yaml": header + """# (b) The UR10e with the Shadow Hand's forearm on its tool flange. The arm's base stands
# 0.75 m behind the table centre; it is turned 180 degrees so that its DH zero pose
# (stretched along the base's -x) points toward the table centre.
directives:
- add_model:
    name: ur10e
    file: package://shadow_hand_ur10e/urdf/ur10e.urdf
- add_weld:
    parent: world
    child: ur10e::ur_base
    X_PC:
      translation: [-0.75, 0.0, 0.0]
      rotation: !Rpy { deg: [0.0, 0.0, 180.0] }
- add_model:
    name: shadow_hand
    file: package://shadow_hand_ur10e/urdf/shadow_hand_right.urdf
- add_weld:
    parent: ur10e::flange
    child: shadow_hand::forearm
""",
    }


def main() -> None:
    URDF_DIR.mkdir(exist_ok=True)
    files = {
        URDF_DIR / "shadow_hand_right.urdf": WriteShadowHandUrdf(),
        URDF_DIR / "floating_base.urdf": WriteFloatingBaseUrdf(),
        URDF_DIR / "ur10e.urdf": WriteUr10eUrdf(),
        URDF_DIR / "table.urdf": WriteTableUrdf(),
    }
    files.update({HERE / name: text for name, text in WriteDirectives().items()})
    for path, text in files.items():
        path.write_text(text)
        print(f"wrote {path.relative_to(HERE.parent.parent)}")


if __name__ == "__main__":
    main()
