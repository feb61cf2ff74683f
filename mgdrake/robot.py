"""The robot model as a Drake package: names, parser and the directives that add the robot.

One source of truth for the names that the Drake plant and the torch kinematics share:
the package and its directory, the model instances, the floating base's and the wrist's
joints, the palm link, and the finger joints (read from the hand's URDF without torch,
so a Drake-only program never builds the torch ``HandModel`` just for names).
"""

import xml.etree.ElementTree as ET
from functools import cache

from pydrake.all import (
    LoadModelDirectives,
    MultibodyPlant,
    Parser,
    ProcessModelDirectives,
)

from mgdrake import MODELS_DIR
from mgdrake.errors import ScenarioError

PACKAGE_NAME = "shadow_hand_ur10e"
PACKAGE_DIR = MODELS_DIR / PACKAGE_NAME
HAND_INSTANCE = "shadow_hand"
BASE_INSTANCE = "floating_base"
ARM_INSTANCE = "ur10e"
TABLE_INSTANCE = "table"
BASE_JOINTS = ("base_x", "base_y", "base_z", "base_roll", "base_pitch", "base_yaw")
TABLE_DIRECTIVE = "table.dmd.yaml"
WRIST_JOINTS = ("WRJ1", "WRJ0")  # held at zero: the hand configuration excludes the wrist
PALM_LINK = "palm"
HAND_URDF = PACKAGE_DIR / "urdf" / "shadow_hand_right.urdf"
HAND_POINTS = PACKAGE_DIR / "hand_points.yaml"
DIRECTIVES = {
    "floating": [TABLE_DIRECTIVE, "floating_hand.dmd.yaml"],
    "arm": [TABLE_DIRECTIVE, "ur10e_hand.dmd.yaml"],
}


@cache
def FingerJointNames() -> tuple[str, ...]:
    """The hand's 22 finger joints in URDF order (the order of every finger vector ``q``)."""
    # The joints' own elements, not mgdrake.hand's parser: the hand package builds on this one.
    return tuple(j.get("name") for j in ET.parse(HAND_URDF).getroot().findall("joint")
                 if j.get("type") in ("revolute", "prismatic")
                 and j.get("name") not in WRIST_JOINTS)


def MakeParser(plant: MultibodyPlant) -> Parser:
    """A parser that resolves ``package://shadow_hand_ur10e/...`` offline."""
    parser = Parser(plant)
    parser.package_map().Add(PACKAGE_NAME, str(PACKAGE_DIR))
    return parser


def AddRobot(plant: MultibodyPlant, *, hand: str) -> dict[str, object]:
    """Adds the table and the robot variant to an unfinalized plant.

    Args:
        plant: the plant.
        hand: "floating" or "arm".

    Returns:
        The model instances added, by name.
    """
    if hand not in DIRECTIVES:
        raise ScenarioError(f"unknown hand variant '{hand}': choose one of {sorted(DIRECTIVES)}")
    return _AddDirectives(plant, DIRECTIVES[hand])


def AddTable(plant: MultibodyPlant):
    """Adds the table (top at z = 0) to an unfinalized plant; returns its model instance."""
    return _AddDirectives(plant, [TABLE_DIRECTIVE])[TABLE_INSTANCE]


def _AddDirectives(plant: MultibodyPlant, names: list[str]) -> dict[str, object]:
    parser = MakeParser(plant)
    added = {}
    for name in names:
        for info in ProcessModelDirectives(LoadModelDirectives(str(PACKAGE_DIR / name)), parser):
            added[info.model_name] = info.model_instance
    return added
