"""Which numerics a 3D-convolution network runs fastest with on this machine, chosen at run time.

CPUs of one kind differ: with AMX (``amx_bf16``), bf16 autocast runs 3D convolutions faster than
fp32; without it (AVX-512 alone, no ``avx512_bf16``) bf16 is slower, and the channels-last memory
format makes fp32 faster. So the choice reads the CPU's flags, never a guess: ``bf16`` where the CPU has AMX or AVX512-BF16, else ``fp32-channels-last``. On CUDA,
bf16 autocast where the GPU supports it, else fp16. ``benchmarks/bench_completion.py`` measures
every path on the machine at hand.
"""
from __future__ import annotations

import contextlib
import logging
import os
import platform
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import torch

log = logging.getLogger(__name__)

MODES = ("auto", "fp32", "fp32-channels-last", "bf16", "fp16")


@lru_cache(maxsize=1)
def cpu_flags() -> frozenset[str]:
    """The CPU's feature flags (``/proc/cpuinfo``; empty where it cannot be read)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return frozenset(line.split(":", 1)[1].split())
    except OSError:
        pass
    return frozenset()


def cpu_has_fast_bf16() -> bool:
    flags = cpu_flags()
    return "amx_bf16" in flags or "avx512_bf16" in flags


@dataclass(frozen=True)
class Numerics:
    """How tensors and modules are prepared and which autocast wraps the forward pass."""

    mode: str  #: one of :data:`MODES` but 'auto'

    @property
    def channels_last(self) -> bool:
        return self.mode in ("fp32-channels-last", "bf16")

    @property
    def dtype(self):
        return {"bf16": torch.bfloat16, "fp16": torch.float16}.get(self.mode)

    def autocast(self, device):
        device = torch.device(device)
        if self.dtype is None:
            return contextlib.nullcontext()
        return torch.autocast(device.type, dtype=self.dtype)

    def prepare(self, x: torch.Tensor) -> torch.Tensor:
        if self.channels_last and x.ndim == 5:
            return x.contiguous(memory_format=torch.channels_last_3d)
        return x

    def prepare_module(self, module: torch.nn.Module) -> torch.nn.Module:
        if self.channels_last:
            module = module.to(memory_format=torch.channels_last_3d)
        return module


def choose_numerics(device, mode: str = "auto") -> Numerics:
    """The numerics for ``device``: ``mode`` if not 'auto', else the fastest this machine supports."""
    if mode not in MODES:
        raise ValueError(f"numerics must be one of {', '.join(MODES)}, got {mode!r}")
    device = torch.device(device)
    if mode != "auto":
        return Numerics(mode)
    if device.type == "cuda":
        return Numerics("bf16" if torch.cuda.is_bf16_supported() else "fp16")
    chosen = "bf16" if cpu_has_fast_bf16() else "fp32-channels-last"
    log.debug("numerics: %s (CPU flags: amx_bf16=%s avx512_bf16=%s)", chosen,
              "amx_bf16" in cpu_flags(), "avx512_bf16" in cpu_flags())
    return Numerics(chosen)


def cpu_description() -> dict:
    """The CPU a timing ran on, for the benchmarks' records: its model name, cores, the flags that
    decide the numerics, and the numerics ``auto`` picks on it."""
    flags = cpu_flags()
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model or platform.processor(), "cores": os.cpu_count(),
            "flags": {f: f in flags for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")},
            "auto_numerics": choose_numerics("cpu").mode}
