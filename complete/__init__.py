"""Learned scene completion (ScanComplete, Dai et al. 2018) and the pipeline that runs every stage.

``from complete import Pipeline, PipelineConfig``: frames to fused grids, completion, mesh and
outputs (:mod:`complete.pipeline`). ``from complete import ScanComplete``:
``ScanComplete.load(path).complete(grids)`` completes a scan's fused grids
(:class:`reconstruct.types.GridHierarchy`) coarse to fine. Both are imported on first use, so
importing this package for the interface (:mod:`complete.types`) imports neither torch nor Open3D.

Sub-packages, by concept (each imports only those after it; setup.cfg's import contracts):

* :mod:`complete.cli`: the command-line entry points (``sc-reconstruct``, ``sc-train``, ...);
* :mod:`complete.pipeline`: ``Pipeline``, the whole run from frames to mesh;
* :mod:`complete.training`: recipes, the loss, the training loop and the label rule;
* :mod:`complete.evaluation`: metrics, methods and baselines, predictions, scoring and reports;
* :mod:`complete.synth`: the procedural training data (``sc-datagen``);
* :mod:`complete.network`: the network, its hierarchy and tiled inference, weights on disk and
  the shipped weights;
* :mod:`complete.data`: the shard format, dataset splits and torch datasets;
* :mod:`complete.types`: what the pipeline hands a completer and gets back.
"""
from complete.types import Completer, CompletionResult, LevelPrediction

__all__ = ["CompletionResult", "Completer", "LevelPrediction", "Pipeline", "PipelineConfig", "ScanComplete"]


def __getattr__(name):  # on first use: the network imports torch, the pipeline reconstruct's fusion
    if name == "ScanComplete":
        from complete.network.hierarchy import ScanComplete

        return ScanComplete
    if name in ("Pipeline", "PipelineConfig"):
        from complete import pipeline

        return getattr(pipeline, name)
    raise AttributeError(f"module 'complete' has no attribute {name!r}")
