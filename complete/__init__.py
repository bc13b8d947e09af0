"""Learned scene completion (ScanComplete, Dai et al. 2018): interface, network, training, and the
pipeline that puts every stage together.

``from complete import ScanComplete``: ``ScanComplete.load(path).complete(grids)`` completes a
scan's fused grids (:class:`reconstruct.types.GridHierarchy`) coarse to fine. The network itself
imports torch; importing this package for the interface alone does not.

``from complete import Pipeline, PipelineConfig``: frames to fused grids, completion, mesh and
outputs (:mod:`complete.pipeline`; ``sc-reconstruct`` is :mod:`complete.cli.reconstruct`). The pipeline sits
here, in the top layer, because it orchestrates ``reconstruct``, ``viz`` and this package; it is
imported on first use too.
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
