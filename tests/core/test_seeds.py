"""Seed lists (rpe-train --seeds, rpe-sweep --seeds) and which configurations batch seeds."""
import pytest

from rpe_core.config import BUFFERS
from rpe_core.training.seeds import parse_seeds, seed_batchable, seed_dir


def test_parse_seeds_ranges_lists_and_duplicates():
    assert parse_seeds('0-3') == [0, 1, 2, 3]
    assert parse_seeds(['0-9']) == list(range(10))
    assert parse_seeds(['0', '1', '5-6']) == [0, 1, 5, 6]
    assert parse_seeds(['2,4']) == [2, 4]
    # order kept, a repeated seed counted once (so no two runs share a directory)
    assert parse_seeds(['0-2', '7', '9,11', '1']) == [0, 1, 2, 7, 9, 11]
    for bad in (['x'], ['5-2'], ['-1'], [''], ['1-'], [], ['a']):
        with pytest.raises(ValueError):
            parse_seeds(bad)


def test_seed_dir_and_batchable(tmp_path):
    assert seed_dir(tmp_path, 3) == tmp_path / 'seed_3'
    assert all(seed_batchable(algo, b) for algo in ('td3', 'sac') for b in BUFFERS)
    assert not seed_batchable('ddpg', 'uniform') and not seed_batchable('td3', 'nope')
