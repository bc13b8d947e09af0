"""Learned scene completion (ScanComplete, Dai et al. 2018): interface, network, training.

``from complete import ScanComplete``: ``ScanComplete.load(path).complete(grids)`` completes a
scan's fused grids (:class:`reconstruct.types.GridHierarchy`) coarse to fine. The network itself
imports torch; importing this package for the interface alone does not.
"""
from .types import CompletionResult, Completer, LevelPrediction

__all__ = ["CompletionResult", "Completer", "LevelPrediction", "ScanComplete"]


def __getattr__(name):  # torch only when the network is asked for
    if name == "ScanComplete":
        from .model import ScanComplete

        return ScanComplete
    raise AttributeError(f"module 'complete' has no attribute {name!r}")
