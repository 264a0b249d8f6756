"""Seed lists and the directory of one seed among several (rpe-train --seeds, rpe-sweep)."""
from __future__ import annotations

from pathlib import Path

from ..config import ALGORITHMS, SEED_BATCHED_BUFFERS

SEED_DIR = 'seed_{}'


def parse_seeds(tokens) -> list[int]:
    """``['0-4', '7', '9,11']`` (or ``'0-3'``) -> [0, 1, 2, 3, 4, 7, 9, 11]: order kept,
    duplicates dropped."""
    if isinstance(tokens, str):
        tokens = [tokens]
    seeds: list[int] = []
    for token in tokens:
        for part in str(token).replace(',', ' ').split():
            try:
                if '-' in part:
                    lo, hi = (int(x) for x in part.split('-', 1))
                    if hi < lo:
                        raise ValueError
                    values = range(lo, hi + 1)
                else:
                    values = [int(part)]
            except ValueError:
                raise ValueError(f'bad seed {part!r}: use integers >= 0, ranges like 0-9, '
                                 f'or lists') from None
            for v in values:
                if v < 0:
                    raise ValueError(f'bad seed {v}: seeds are >= 0')
                if v not in seeds:
                    seeds.append(v)
    if not seeds:
        raise ValueError('no seeds given')
    return seeds


def seed_dir(out, seed: int) -> Path:
    return Path(out) / SEED_DIR.format(seed)


def seed_batchable(algo: str, buffer: str) -> bool:
    """Whether ``rpe-train --seeds`` trains this algo/buffer in one batched process."""
    return algo in ALGORITHMS and buffer in SEED_BATCHED_BUFFERS
