"""Pre-grasps from disk, whichever form they were saved in: ``LoadPreGraspsFrom``.

Lives with the dataset store, not with the PreGrasp record (``mgdrake.grasp.pregrasp``),
because it reads dataset directories: the grasp package sits below the dataset and never
imports it.
"""

from pathlib import Path

from mgdrake.dataset.store import ReadDataset
from mgdrake.grasp.pregrasp import (
    LoadPreGrasps,
    PreGrasp,
    PreGraspError,
    PreGraspsFromBatch,
)
from mgdrake.hand.hand_model import HandModel


def LoadPreGraspsFrom(path: Path, *, limit: int | None = None) -> list[PreGrasp]:
    """Pre-grasps from a PreGrasp YAML file or a Grasp'Em dataset directory.

    Args:
        path: a file written by ``SavePreGrasps`` (or one PreGrasp YAML), a dataset
            directory (``manifest.json`` + shards, from ``apps/synthesize.py``), or a
            directory of such YAML files (e.g. an end-to-end ``pregrasp_cache``), read in
            name order.
        limit: keep at most this many (the first ones); None keeps all.

    Raises:
        PreGraspError: the path does not exist or holds no pre-grasps.
    """
    path = Path(path)
    if path.is_dir() and not (path / "manifest.json").exists() and any(path.glob("*.yaml")):
        pregrasps = [p for f in sorted(path.glob("*.yaml")) for p in LoadPreGrasps(f)]
    elif path.is_dir():
        if not (path / "manifest.json").exists():
            raise PreGraspError(f"{path} is a directory without manifest.json; pass a "
                                f"Grasp'Em dataset directory or a PreGrasp YAML file")
        link_names = HandModel().link_names
        pregrasps = [p for batch in ReadDataset(path)
                     for p in PreGraspsFromBatch(batch, link_names)]
    elif path.is_file():
        pregrasps = LoadPreGrasps(path)
    else:
        raise PreGraspError(f"{path} does not exist")
    if not pregrasps:
        raise PreGraspError(f"{path} holds no pre-grasps")
    return pregrasps[:limit] if limit else pregrasps
