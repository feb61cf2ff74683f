"""pybullet's source archive, the offline source of the procedural objects (defined once).

The pybullet source distribution on the package index (``pybullet==3.2.7``, zlib licence)
ships 1000 procedurally generated objects (``pybullet_data/random_urdfs/NNN/NNN.obj``).
``objects/make_procedural.py`` (the ``ood_procedural`` split) and
``benchmarks/check_procedural_meshes.py`` (every one of them through the pipeline) read them
from the archive, fetched once with pip and checked against ``SHA256``. Nothing at run time or
in the tests fetches it.
"""

import hashlib
import subprocess
import sys
import tarfile
from pathlib import Path

from mgdrake.errors import MgdrakeError

REQUIREMENT = "pybullet==3.2.7"
ARCHIVE = "pybullet-3.2.7.tar.gz"
# Measured on the archive pip served for the requirement (80,508,379 bytes).
SHA256 = "042879db8d101ac7590dee475fc6aded508b85fe1273fdbbfde1d88bd200e14f"
LICENCE_MEMBER = "pybullet-3.2.7/LICENSE.txt"


class ArchiveError(MgdrakeError, ValueError):
    """The archive is not the one this project checked."""


def CheckedArchive(archive: Path) -> Path:
    """``archive`` after checking its sha256.

    Raises:
        ArchiveError: a missing file or another sha256.
    """
    archive = Path(archive)
    if not archive.is_file():
        raise ArchiveError(f"{archive}: no such file (fetch it with: pip download --no-deps "
                           f"--no-binary :all: {REQUIREMENT} -d DIR)")
    digest = hashlib.sha256(archive.read_bytes()).hexdigest()
    if digest != SHA256:
        raise ArchiveError(f"{archive}: sha256 {digest}, expected {SHA256}; not using it")
    return archive


def FetchArchive(directory: Path) -> Path:
    """Downloads the archive with pip into ``directory`` and checks it (needs the network)."""
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary",
                    ":all:", REQUIREMENT, "-d", str(directory)], check=True)
    return CheckedArchive(Path(directory) / ARCHIVE)


def ExtractMeshes(archive: Path, directory: Path) -> tuple[list[Path], Path]:
    """The 1000 random_urdfs meshes (sorted) and the licence file, extracted to ``directory``."""
    with tarfile.open(CheckedArchive(archive)) as tar:
        members = [m for m in tar.getmembers()
                   if "/random_urdfs/" in m.name and m.name.endswith(".obj")]
        tar.extractall(directory, members=members + [tar.getmember(LICENCE_MEMBER)],
                       filter="data")
    return sorted(Path(directory) / m.name for m in members), Path(directory) / LICENCE_MEMBER
