"""Learned scene completion (ScanComplete, Dai et al. 2018): interface, network, training."""
from .types import CompletionResult, Completer

__all__ = ["CompletionResult", "Completer"]
