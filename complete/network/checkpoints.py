"""Trained weights and training checkpoints on disk.

* **Weights** of one hierarchy level: ``levelK.safetensors`` (the parameters; loading executes
  no pickled code) and ``levelK.json`` beside it (the :class:`~complete.network.level.LevelConfig`, the
  weights format and architecture versions, and how they were trained). A *model* is a folder
  holding one such pair per level; :class:`complete.network.hierarchy.ScanComplete` loads it. The
  label head (:mod:`complete.network.labels`) is kept the same way, with the helpers below.
* **Checkpoints** of a training run: ``checkpoint.pt``, a dict of tensors and plain values
  (model and optimizer state, step, config, format version) that ``torch.load(...,
  weights_only=True)`` reads.

Anything that does not match the code (format, architecture, level) fails with a
:class:`~reconstruct.runtime.errors.CheckpointError` that says what was expected and what was found.
"""
from __future__ import annotations

import json
from pathlib import Path

import torch

from complete.network.level import ARCH_VERSION, LevelConfig, LevelNet
from reconstruct.runtime.errors import CheckpointError
from reconstruct.runtime.outputs import atomic_path, outputs_together
from semantics.labels import NUM_CLASSES

WEIGHTS_FORMAT = "scancomplete-level-weights"
WEIGHTS_VERSION = 1
CHECKPOINT_FORMAT = "scancomplete-checkpoint"
CHECKPOINT_VERSION = 1


def level_files(folder, level: int) -> tuple[Path, Path]:
    """The (safetensors, json) paths of ``level``'s weights in ``folder``."""
    folder = Path(folder)
    return folder / f"level{level}.safetensors", folder / f"level{level}.json"


def write_weights(module: torch.nn.Module, tensors, meta, doc: dict, metadata: dict) -> Path:
    """Write ``module``'s parameters as the safetensors file ``tensors`` (with ``metadata``) and
    ``doc`` as the JSON ``meta`` beside it: both or neither, each atomically."""
    from safetensors.torch import save_file

    state = {k: v.detach().cpu().contiguous() for k, v in module.state_dict().items()}
    with outputs_together():
        with atomic_path(tensors) as tmp:
            save_file(state, str(tmp), metadata=metadata)
        with atomic_path(meta) as tmp:
            Path(tmp).write_text(json.dumps(doc, indent=2))
    return Path(tensors)


def decode_record(bias: torch.Tensor | None) -> dict:
    """The ``decode`` member of a weights JSON that holds the label rule's ``bias`` (none: {})."""
    return {} if bias is None else {"decode": {"label_bias": [float(b) for b in bias]}}


def save_level(net: LevelNet, folder, info: dict | None = None) -> Path:
    """Write ``net``'s weights as ``folder/levelK.safetensors`` + ``levelK.json`` (atomically)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    tensors, meta = level_files(folder, net.config.level)
    doc = {"format": WEIGHTS_FORMAT, "version": WEIGHTS_VERSION, "arch_version": ARCH_VERSION,
           "config": net.config.to_dict(), "info": info or {}, **decode_record(net.label_bias)}
    return write_weights(net, tensors, meta, doc, {"format": WEIGHTS_FORMAT, "level": str(net.config.level)})


def read_json(path, kind: str = "weights") -> dict | list:
    """The JSON document ``path`` beside a set of weights (``kind``, as errors name it)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such {kind} file") from None
    except (OSError, ValueError) as err:
        raise CheckpointError(f"{path}: not a readable {kind} JSON ({err})") from None


def read_level_json(path) -> dict:
    """The JSON beside a level's weights, checked for format and versions."""
    path = Path(path)
    doc = read_json(path)
    if not isinstance(doc, dict) or doc.get("format") != WEIGHTS_FORMAT:
        raise CheckpointError(f"{path}: expected {WEIGHTS_FORMAT!r} weights, found "
                              f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    if doc.get("version") != WEIGHTS_VERSION or doc.get("arch_version") != ARCH_VERSION:
        raise CheckpointError(f"{path}: weights format {doc.get('version')} / architecture {doc.get('arch_version')}, "
                              f"this code reads format {WEIGHTS_VERSION} / architecture {ARCH_VERSION}")
    return doc


def read_tensors(path) -> dict:
    """The tensors of the safetensors file ``path`` (beside its JSON), on the CPU."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    try:
        return load_file(str(path), device="cpu")
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such weights file (its JSON is there)") from None
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file ({err})") from None


def load_level(folder, level: int, device="cpu") -> tuple[LevelNet, dict]:
    """The network of ``level`` from ``folder`` (and its JSON document)."""
    tensors, meta = level_files(folder, level)
    doc = read_level_json(meta)
    try:
        config = LevelConfig.from_dict(doc["config"])
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{meta}: bad level config ({err})") from None
    if config.level != level:
        raise CheckpointError(f"{meta}: expected the weights of level {level}, found level {config.level}")
    state = read_tensors(tensors)
    net = LevelNet(config)
    load_state(net, state, tensors)
    net.label_bias = label_bias(doc, meta)
    return net.to(device).eval(), doc


def label_bias(doc: dict, path) -> torch.Tensor | None:
    """The label rule's (12,) bias in the weights JSON ``doc`` (read from ``path``), or None."""
    bias = doc.get("decode", {}).get("label_bias")
    if bias is None:
        return None
    if not (isinstance(bias, list) and len(bias) == NUM_CLASSES and all(isinstance(b, (int, float)) for b in bias)):
        raise CheckpointError(f"{path}: decode.label_bias must be {NUM_CLASSES} numbers, found {bias!r}")
    return torch.tensor(bias, dtype=torch.float32)


def write_decode(meta, doc: dict, decode: dict | None) -> Path:
    """Write the weights JSON ``doc`` back to ``meta`` with ``decode`` (the decision rules of
    inference, e.g. ``label_bias``), keeping everything else (atomically); None removes them."""
    doc = dict(doc)
    if decode is None:
        doc.pop("decode", None)
    else:
        doc["decode"] = decode
    with atomic_path(meta) as tmp:
        Path(tmp).write_text(json.dumps(doc, indent=2))
    return Path(meta)


def set_decode(folder, level: int, decode: dict | None) -> Path:
    """Write ``decode`` (the decision rules of inference, e.g. ``label_bias``) into ``level``'s JSON
    in ``folder``, keeping its weights and everything else (atomically); None removes them."""
    _, meta = level_files(folder, level)
    return write_decode(meta, read_level_json(meta), decode)


def load_state(net: torch.nn.Module, state: dict, source) -> None:
    """``net.load_state_dict(state)``, failing in one line when names or shapes differ."""
    mine = net.state_dict()
    missing, unexpected = sorted(set(mine) - set(state)), sorted(set(state) - set(mine))
    if missing or unexpected:
        raise CheckpointError(f"{source}: parameters do not match the architecture in its config "
                              f"(missing {missing[:3]}{'...' if len(missing) > 3 else ''}, "
                              f"unexpected {unexpected[:3]}{'...' if len(unexpected) > 3 else ''})")
    for k, v in mine.items():
        if tuple(state[k].shape) != tuple(v.shape):
            raise CheckpointError(f"{source}: parameter {k} has shape {tuple(state[k].shape)}, "
                                  f"the architecture expects {tuple(v.shape)}")
    net.load_state_dict(state)


def model_levels(folder) -> list[int]:
    """The levels whose weights ``folder`` holds, finest first."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CheckpointError(f"{folder}: expected a folder of ScanComplete weights (level0.safetensors + "
                              f"level0.json, ...), found {'a file' if folder.exists() else 'nothing'}")
    levels = sorted(int(p.stem[5:]) for p in folder.glob("level*.json") if p.stem[5:].isdigit())
    if not levels:
        raise CheckpointError(f"{folder}: holds no level*.json weights")
    return levels


# -- checkpoints -----------------------------------------------------------------------------------
def save_checkpoint(path, net: torch.nn.Module, optimizer, step: int, config: LevelConfig, train: dict,
                    extra: dict | None = None) -> Path:
    """A training checkpoint (atomically); ``torch.load(path, weights_only=True)`` reads it."""
    doc = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "arch_version": ARCH_VERSION,
           "config": config.to_dict(), "train": json.loads(json.dumps(train)), "step": int(step),
           "model": net.state_dict(), "optimizer": optimizer.state_dict(), "extra": extra or {}}
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(doc, tmp)
    return path


def load_checkpoint(path, config: LevelConfig | None = None) -> dict:
    """A checkpoint's dict, checked against the code (and ``config``, when given)."""
    path = Path(path)
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise CheckpointError(f"{path}: no such checkpoint") from None
    except Exception as err:  # torch raises many kinds for a file that is not a checkpoint  # noqa: BLE001
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(err).__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else ''})") from None
    if not isinstance(doc, dict) or doc.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: expected a {CHECKPOINT_FORMAT!r} file")
    if doc.get("version") != CHECKPOINT_VERSION or doc.get("arch_version") != ARCH_VERSION:
        raise CheckpointError(f"{path}: checkpoint format {doc.get('version')} / architecture "
                              f"{doc.get('arch_version')}, this code reads {CHECKPOINT_VERSION} / {ARCH_VERSION}")
    if config is not None and doc.get("config") != config.to_dict():
        theirs = doc.get("config") or {}
        diff = {k: (theirs.get(k), v) for k, v in config.to_dict().items() if theirs.get(k) != v}
        raise CheckpointError(f"{path}: checkpoint of another architecture: "
                              + ", ".join(f"{k} {a!r} there, {b!r} asked for" for k, (a, b) in diff.items()))
    return doc

