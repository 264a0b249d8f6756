"""Mixed precision of the updates: ``agent.precision`` = ``fp32`` | ``bf16`` | ``auto``.

``auto`` is ``bf16`` on CUDA and on a CPU with bf16 matmul instructions (``avx512_bf16`` or
``amx_bf16``), ``fp32`` elsewhere (emulated bf16 is slower than fp32); the run records
the precision it resolved to (config.yaml ``meta.precision``). It is an option, not the
default: bf16 learned differently on Hopper (docs/training.md), and no equivalence test
at the study's scale has been run.

``bf16`` runs the networks' matmuls under ``torch.autocast`` in bfloat16 (on CPU this uses
AMX / AVX512-BF16 where the CPU has them; on CUDA the tensor cores). Everything else stays
fp32: the master weights and their gradients (autocast casts on the fly, and the cast's
backward returns fp32), Adam's moments, the Polyak-averaged target weights, the TD target y,
every loss and every priority. The networks return fp32 outputs (``nets.py`` casts them), so
the loss code is the same for both precisions. Acting and evaluation always run in fp32.
"""
from __future__ import annotations

import contextlib

import torch

from ..config import PRECISIONS


# CPU flags (/proc/cpuinfo) of native bf16 matmuls
BF16_CPU_FLAGS = ('avx512_bf16', 'amx_bf16')


def resolve_precision(precision: str, device: torch.device, cpu_flags=None) -> str:
    """``fp32`` or ``bf16``: ``precision`` itself, or what ``auto`` means on ``device``.
    ``cpu_flags``: the CPU's ISA flags (default: this machine's, ``provenance.cpu``)."""
    if precision != 'auto':
        return precision
    if device.type == 'cuda':
        return 'bf16'
    if cpu_flags is None:
        from ..provenance import cpu
        cpu_flags = cpu()['isa']
    return 'bf16' if any(f in cpu_flags for f in BF16_CPU_FLAGS) else 'fp32'


def autocast(device: torch.device, precision: str):
    """A context manager for one forward pass at ``precision`` (resolved) on ``device``."""
    if precision == 'fp32':
        return contextlib.nullcontext()
    if precision == 'bf16':
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    raise ValueError(f'agent.precision must be one of {PRECISIONS}, got {precision!r}')
