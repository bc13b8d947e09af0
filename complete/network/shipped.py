"""The ScanComplete weights that ship inside the package.

They live in ``complete/network/weights/NAME/``, one folder per set: ``level0.safetensors`` +
``level0.json`` to ``level2.*``, in the format of :mod:`complete.network.checkpoints`, and the
label head ``labels.safetensors`` + ``labels.json`` (:mod:`complete.network.labels`), installed
with the package as package data (``[options.package_data]`` in setup.cfg). ``cpu`` (the ``cpu``
recipe's) is what completion uses by default; ``procedural`` (the ``procedural`` recipe's: the
paper's targets and views) is where ``cpu`` is fine-tuned from, and what the paper's tables
measure. The folders are data, not Python packages. This module imports neither numpy nor torch,
so that a run can learn that no weights ship without importing torch.
"""
from __future__ import annotations

from pathlib import Path

#: The folder of the shipped weights sets.
WEIGHTS = Path(__file__).resolve().parent / "weights"

#: The folder of the default weights (it may be missing or empty: no weights ship with this installation).
SHIPPED = WEIGHTS / "cpu"


def weights_folder(name: str) -> Path:
    """The folder of the shipped weights set ``name`` (``cpu``: :data:`SHIPPED`)."""
    return SHIPPED if name == "cpu" else WEIGHTS / name


def shipped_weights() -> Path | None:
    """:data:`SHIPPED` when it holds any weights file (``level*.json`` or ``level*.safetensors``),
    else None. A folder with some files but not a whole model is returned too, so that loading it
    says what is wrong instead of the run quietly skipping completion."""
    folder = SHIPPED
    if not folder.is_dir():
        return None
    if any(folder.glob("level*.json")) or any(folder.glob("level*.safetensors")):
        return folder
    return None
