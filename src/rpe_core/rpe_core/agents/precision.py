"""Mixed precision of the updates: ``agent.precision`` = ``fp32`` | ``bf16``.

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


def autocast(device: torch.device, precision: str):
    """A context manager for one forward pass at ``precision`` on ``device``."""
    if precision == 'fp32':
        return contextlib.nullcontext()
    if precision == 'bf16':
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    raise ValueError(f'agent.precision must be one of {PRECISIONS}, got {precision!r}')
