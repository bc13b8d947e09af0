"""Learned scene completion (ScanComplete, Dai et al. 2018) and the pipeline that runs every stage.

``from complete import Pipeline, PipelineConfig, FusionConfig, load_frames``: frames to fused
grids, completion, mesh and outputs (:mod:`complete.pipeline`), with every setting a run takes
(:class:`PipelineConfig`, whose ``completion`` is a :class:`CompletionConfig`).
``from complete import ScanComplete``: ``ScanComplete.load(path).complete(grids)`` completes a
scan's fused grids (:class:`reconstruct.types.GridHierarchy`) coarse to fine. The names are
imported on first use, so importing this package for the interface (:mod:`complete.types`)
imports neither torch nor Open3D.

Modules and sub-packages, by concept (each imports only those after it; setup.cfg's import
contracts):

* :mod:`complete.cli`: the command-line entry points (``sc-reconstruct``, ``sc-train``, ...);
* :mod:`complete.batch`: many scans on local processes or a Dask cluster (``--rgbd-list``);
* :mod:`complete.run`: one scan from its folder to every output it asks for (``--rgbd``);
* :mod:`complete.pipeline`: ``Pipeline``, the whole run from frames to mesh;
* :mod:`complete.adapt`: per-scan adaptation, the network fine-tuned on the scan's own frames;
* :mod:`complete.training`: recipes, the loss, the training loop, the label head and the label rule;
* :mod:`complete.evaluation`: metrics, methods and baselines, predictions, scoring and reports;
* :mod:`complete.synth`: the procedural training data (``sc-datagen``);
* :mod:`complete.selfsup`: self-supervised pairs of real RGB-D sequences (``sc-datagen --rgbd``);
* :mod:`complete.network`: the network, its hierarchy and tiled inference, the label head,
  weights on disk and the shipped weights;
* :mod:`complete.meshing`: a completion as a mesh (the signed surface, restraint, holes);
* :mod:`complete.config`: the completion's settings (``CompletionConfig``);
* :mod:`complete.data`: the shard format, dataset splits and torch datasets;
* :mod:`complete.restraint`: where completed surface may stand;
* :mod:`complete.types`: what the pipeline hands a completer and gets back.
"""
from complete.types import Completer, CompletionResult, LevelPrediction

#: Where each public name lives; imported when first read.
_LAZY = {
    "ScanComplete": "complete.network.hierarchy",
    "Pipeline": "complete.pipeline",
    "PipelineConfig": "complete.pipeline",
    "PipelineResult": "complete.pipeline",
    "CompletionConfig": "complete.config",
    "AdaptConfig": "complete.adapt",
    "RestraintConfig": "complete.restraint",
    "FrameSource": "complete.run",
    "ScanRequest": "complete.run",
    "run_scan": "complete.run",
    "FusionConfig": "reconstruct.fusion",
    "TrackingConfig": "reconstruct.tracking",
    "MeshConfig": "viz.mesh",
    "load_frames": "reconstruct.readers",
}

__all__ = ["CompletionResult", "Completer", "LevelPrediction", *_LAZY]


def __getattr__(name):  # on first use: the network imports torch, the pipeline reconstruct's fusion
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'complete' has no attribute {name!r}")
