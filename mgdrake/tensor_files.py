"""Reading safetensors files with their header metadata in one pass (no pickles anywhere).

Checkpoints tag their files with a ``format`` entry in the safetensors header; the loaders
(``mgdrake.diffusion.checkpoint``, ``mgdrake.lifting.policy``) read the tensors and that
header together and turn ``TENSOR_FILE_ERRORS`` into their own checkpoint errors.
"""

from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open

# What a missing, truncated or foreign file raises while being read.
TENSOR_FILE_ERRORS = (SafetensorError, OSError, ValueError)


def ReadTensorFile(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """(tensors, header metadata) of a safetensors file, read once.

    Raises:
        One of ``TENSOR_FILE_ERRORS``: the file is missing or corrupt.
    """
    with safe_open(str(path), framework="pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}, dict(f.metadata() or {})
