"""mgdrake: multi-object dexterous grasping with a Shadow Hand on a UR10e, built on Drake.

The package is organised as the pipeline: objects and scenes (``mgdrake.objects``,
``mgdrake.scene``), the hand model (``mgdrake.hand``), grasp synthesis (``mgdrake.grasp``),
reaching (``mgdrake.planning``), lifting (``mgdrake.lifting``) and the Drake station
(``mgdrake.station``).
"""

from pathlib import Path

__version__ = "0.1.0"

# The repository root holds the model package and the object library next to the library.
REPO_ROOT = Path(__file__).resolve().parent.parent
MODELS_DIR = REPO_ROOT / "models"
OBJECTS_DIR = REPO_ROOT / "objects"
# The committed trained weights: every default checkpoint path starts here.
CHECKPOINTS_DIR = REPO_ROOT / "checkpoints"
