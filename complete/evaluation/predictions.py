"""Prediction folders: what ``sc-predict`` writes and ``sc-eval`` reads (format :data:`PREDICTION_FORMAT`).

::

    PRED/prediction.json    method, weights, git commit, data folder, its seed and split, per-scene
                            seconds and mesh faces (see :func:`produce`)
    PRED/scene-NNNNNN.npz   per shard of the split: ``tdf`` (X, Y, Z) float16 voxels in [0, 3] and
                            ``labels`` (X, Y, Z) uint8 class ids, on the shard's level-0 grid
    PRED/scene-NNNNNN.ply   optional: the output mesh in the scene's world frame (the shard's
                            frame, y up), metres, with a ``label`` vertex property
"""
from __future__ import annotations

import json
import subprocess
import sys
import time
import zipfile
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from complete.data.format import MANIFEST, TRUNCATION, key
from complete.data.splits import read_split
from complete.evaluation.methods import METHODS, MethodOptions, Prediction
from reconstruct.runtime.errors import InputError, SettingError
from reconstruct.runtime.outputs import check_outputs, make_output_folder, outputs_together, write_json, write_npz
from semantics.labels import NUM_CLASSES

#: Version of the prediction folder's layout; folders of another version are refused.
PREDICTION_FORMAT = 1


PREDICTION_JSON = "prediction.json"


def git_commit() -> str | None:
    """The checkout's commit (with ``+dirty`` when tracked files changed), or None outside one."""
    root = Path(__file__).resolve().parents[1]
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("+dirty" if dirty else "")


def progress_bar(items, desc: str, progress: bool | None):
    from tqdm import tqdm

    return tqdm(items, desc=desc, unit="scene", file=sys.stderr, dynamic_ncols=True,
                disable=(not sys.stderr.isatty()) if progress is None else not progress)


def _check_prediction(pred: Prediction, shape, name: str, method: str) -> None:
    if pred.tdf.shape != tuple(shape) or pred.labels.shape != tuple(shape):
        raise ValueError(f"method {method!r} on {name}: tdf {pred.tdf.shape} and labels {pred.labels.shape} must "
                         f"have the shard's level-0 shape {tuple(shape)}")


def produce(data, out, method: str = "ours", options: MethodOptions | None = None, force: bool = False,
            progress: bool | None = None) -> dict:
    """Run ``method`` on every shard of the split ``data`` and write the prediction folder ``out``
    (see the module docstring); returns what ``prediction.json`` holds.

    The folder's files appear together when every scene is done (:func:`reconstruct.runtime.outputs.outputs_together`):
    an interrupted run leaves nothing. ``out`` must be new or empty unless ``force``."""
    options = options or MethodOptions()
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    entry = METHODS[method]
    split = read_split(data, options.level)
    out = Path(out)
    if out.is_dir() and any(out.iterdir()) and not force:
        raise SettingError(f"{out}: already holds files; pass {{}} to overwrite the predictions there", "force")
    files = [out / shard["file"] for shard in split.shards]
    if options.mesh:
        files += [(out / shard["file"]).with_suffix(".ply") for shard in split.shards]
    check_outputs(files + [out / PREDICTION_JSON], folders=[out], force=True,
                  inputs=[split.root / MANIFEST] + [split.root / shard["file"] for shard in split.shards])
    weights = None
    if entry.uses_weights:
        from complete.network.shipped import shipped_weights

        weights = Path(options.weights) if options.weights is not None else shipped_weights()
        if weights is None:
            raise SettingError(f"{{}} {method} needs {{}} DIR (a folder of level0-2.safetensors + .json as "
                               f"sc-train writes); no trained weights ship with this installation", "method", "weights")
    options = replace(options, weights=weights)
    run = entry.make(options)  # loads the weights: bad ones fail before any scene is completed
    record = {
        "format_version": PREDICTION_FORMAT, "method": method, "description": entry.description,
        "weights": str(weights.resolve()) if weights is not None else None, "device": options.device,
        "commit": git_commit(), "data": str(split.root.resolve()), "data_seed": split.manifest.get("seed"),
        "split": split.manifest.get("split"), "data_code_version": split.manifest.get("code_version"),
        "mesh": options.mesh, "level": options.level,
        "restraint": asdict(options.restraint) if method == "ours" and options.mesh else None, "scenes": {},
    }
    with outputs_together():
        make_output_folder(out)
        for shard in progress_bar(split.shards, f"sc-predict {method}", progress):
            arrays = split.load(shard)
            shape = arrays[key(0, "known")].shape
            t = time.perf_counter()
            pred = run(arrays)
            seconds = time.perf_counter() - t
            _check_prediction(pred, shape, shard["file"], method)
            tdf = np.clip(np.asarray(pred.tdf, np.float32), 0, TRUNCATION)
            write_npz({"tdf": tdf.astype(np.float16), "labels": np.asarray(pred.labels, np.uint8)}, out / shard["file"])
            faces = None
            if options.mesh:
                faces = 0 if pred.mesh is None else len(pred.mesh.faces)
                if faces:
                    from viz.export import write_mesh

                    write_mesh(pred.mesh, (out / shard["file"]).with_suffix(".ply"))
            record["scenes"][shard["file"]] = dict({"seed": shard["seed"], "seconds": round(seconds, 3),
                                                    "mesh_faces": faces}, **pred.info)
        record["seconds_total"] = round(sum(s["seconds"] for s in record["scenes"].values()), 3)
        write_json(record, out / PREDICTION_JSON)
    return record


def read_prediction_record(pred) -> dict:
    """A prediction folder's ``prediction.json``, checked for its format version."""
    pred = Path(pred)
    if not pred.is_dir():
        raise InputError(f"{pred}: no such folder (expected a prediction folder written by sc-predict)")
    path = pred / PREDICTION_JSON
    if not path.is_file():
        raise InputError(f"{pred}: no {PREDICTION_JSON}; expected a prediction folder written by sc-predict")
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable prediction record ({err})") from None
    if not isinstance(record, dict) or record.get("format_version") != PREDICTION_FORMAT:
        version = record.get("format_version") if isinstance(record, dict) else None
        raise InputError(f"{path}: prediction format {version!r}, this code reads format {PREDICTION_FORMAT}; "
                         f"rerun sc-predict")
    return record


def read_scene_prediction(path, shape) -> tuple[np.ndarray, np.ndarray]:
    """(tdf float32 clipped to [0, 3], labels uint8) of one scene's prediction file, checked
    against the shard's level-0 ``shape``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: the prediction of this shard is missing")
    try:
        with np.load(path) as data:
            missing = {"tdf", "labels"} - set(data.files)
            if missing:
                raise InputError(f"{path}: lacks {', '.join(sorted(missing))}; expected tdf and labels")
            tdf, labels = data["tdf"], data["labels"]
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
        raise InputError(f"{path}: not a readable prediction ({err})") from None
    for name, a in (("tdf", tdf), ("labels", labels)):
        if a.shape != tuple(shape):
            raise InputError(f"{path}: {name} has shape {a.shape}, but the shard's level-0 grid is {tuple(shape)}")
    if not np.issubdtype(tdf.dtype, np.floating) or not np.isfinite(tdf).all():
        raise InputError(f"{path}: tdf must be finite floats (voxels in [0, 3]), got {tdf.dtype} with "
                         f"{'non-finite values' if np.issubdtype(tdf.dtype, np.floating) else 'no floats'}")
    in_range = labels.size == 0 or (labels.min() >= 0 and labels.max() < NUM_CLASSES)
    if not np.issubdtype(labels.dtype, np.integer) or not in_range:
        raise InputError(f"{path}: labels must be class ids in [0, {NUM_CLASSES - 1}], got {labels.dtype}"
                         + (f" in [{labels.min()}, {labels.max()}]" if labels.size else ""))
    return np.clip(tdf.astype(np.float32), 0, TRUNCATION), labels.astype(np.uint8)
