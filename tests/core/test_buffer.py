"""ReplayBuffer + TransitionStorage: wrap-around, validation, stale priority updates,
dtypes and memory, checkpoints through np.savez."""
import numpy as np
import pytest

from rpe_core.replay.api import SampledBatch
from rpe_core.replay.buffer import ReplayBuffer
from rpe_core.replay.storage import TransitionStorage
from rpe_core.replay.strategies import STRATEGY_NAMES, make_strategy

OBS, ACT = 3, 2


def batch(n, start=0):
    """n distinguishable transitions: obs[i] = start + i everywhere."""
    v = np.arange(start, start + n, dtype=np.float32)
    return dict(obs=np.repeat(v[:, None], OBS, 1), action=np.repeat(v[:, None], ACT, 1) / 1e3,
                reward=v, next_obs=np.repeat(v[:, None], OBS, 1) + 0.5,
                terminated=(np.arange(n) % 2 == 0), truncated=np.zeros(n, dtype=bool))


def buffer(name='per', capacity=10):
    return ReplayBuffer(capacity, OBS, ACT, name)


# ---------------------------------------------------------------------- storage
def test_storage_dtypes_and_nbytes():
    s = TransitionStorage(100, 17, 6)
    arrays = [s.obs, s.action, s.reward, s.next_obs, s.terminated, s.truncated, s.log_prob,
              s.write_stamp]
    assert all(a.dtype in (np.float32, np.uint8, np.int64) for a in arrays)
    assert s.obs.dtype == s.reward.dtype == np.float32
    assert s.nbytes == sum(a.nbytes for a in arrays)
    assert s.nbytes == 100 * (4 * (17 + 6 + 1 + 17 + 1 + 1 + 1) + 8)


def test_single_and_batched_add():
    b = buffer()
    idx = b.add(np.ones(OBS), np.zeros(ACT), 1.0, np.ones(OBS), True, False)
    assert idx.tolist() == [0] and idx.dtype == np.int64
    idx = b.add(**batch(4))
    assert idx.tolist() == [1, 2, 3, 4]
    assert (b.size, b.inserts) == (5, 5)


def test_wrap_around_overwrites_oldest():
    b = buffer(capacity=10)
    b.add(**batch(8))
    idx = b.add(**batch(5, start=100))
    assert idx.tolist() == [8, 9, 0, 1, 2]
    assert (b.size, b.inserts) == (10, 13)
    data = b.storage.get(np.arange(10))
    np.testing.assert_array_equal(data.reward, [102, 103, 104, 3, 4, 5, 6, 7, 100, 101])
    np.testing.assert_array_equal(data.next_obs[:, 0], data.reward + 0.5)
    assert data.terminated.dtype == np.float32
    np.testing.assert_array_equal(b.storage.write_stamp, [11, 12, 13, 4, 5, 6, 7, 8, 9, 10])
    assert b.add(**batch(1)).tolist() == [3]


@pytest.mark.parametrize('field, value, match', [
    ('obs', np.zeros((4, OBS + 1)), 'obs has shape'),
    ('action', np.zeros((3, ACT)), 'action has shape'),
    ('reward', np.zeros(5), 'reward has shape'),
    ('next_obs', np.full((4, OBS), np.nan), 'next_obs contains non-finite'),
    ('reward', np.array([0, np.inf, 0, 0]), 'reward contains non-finite'),
    ('terminated', np.array([0, 2, 0, 0]), 'terminated must be 0/1'),
])
def test_add_validates(field, value, match):
    b = buffer()
    kwargs = batch(4)
    kwargs[field] = value
    with pytest.raises(ValueError, match=match):
        b.add(**kwargs)
    assert b.size == 0 and b.inserts == 0


def test_add_larger_than_capacity_raises():
    with pytest.raises(ValueError, match='exceeds capacity'):
        buffer(capacity=3).add(**batch(4))


# ---------------------------------------------------------------------- sampling
def test_sample_errors():
    b = buffer()
    with pytest.raises(ValueError, match='empty'):
        b.sample(4, np.random.default_rng(0))
    b.add(**batch(3))
    with pytest.raises(ValueError, match='batch_size'):
        b.sample(0, np.random.default_rng(0))


@pytest.mark.parametrize('name', STRATEGY_NAMES)
def test_sample_returns_consistent_batch(name):
    b = buffer(name, capacity=50)
    b.add(**batch(30))
    s = b.sample(8, np.random.default_rng(0), actor_batch_size=4)
    assert isinstance(s, SampledBatch)
    n = {'la3p': 4 + 4 + 2, 'signed_rpe': 8 + 4}.get(name, 8)
    assert len(s.data) == n == s.indices.size == s.weights.size == s.roles.size
    assert s.indices.max() < 30 and s.generation == 30
    np.testing.assert_array_equal(s.data.reward, s.indices.astype(np.float32))
    assert s.data.obs.dtype == np.float32 and s.roles.dtype == np.uint8


# ---------------------------------------------------------------------- priorities
def test_new_transitions_enter_with_max_priority():
    b = buffer()
    b.add(**batch(4))
    b.update_priorities([0, 1], [3.0, 0.5], generation=b.inserts)
    b.add(**batch(1))
    assert b.strategy.get_priorities([4])[0] == 3.0
    assert b.priority_stats() == {'min': 0.5, 'max': 3.0, 'mean': pytest.approx(8.5 / 5)}  # 3 + .5 + 1 + 1 + 3


def test_update_discards_invalid_and_stale():
    b = buffer(capacity=10)
    b.add(**batch(6))
    s = b.sample(6, np.random.default_rng(0))
    gen = s.generation                                  # 6
    b.add(**batch(6, start=50))                         # slots 6..9, 0, 1 rewritten
    idx = np.array([0, 1, 2, 3, 4, 9, -1, 10, 5])
    pri = np.array([7.0, 7.0, 2.0, np.nan, -1.0, 7.0, 2.0, 2.0, np.inf])
    applied, stale = b.update_priorities(idx, pri, gen)
    # slots 0, 1, 9 stale; 3 (nan), 4 (neg), -1, 10 (range), 5 (inf) dropped; only 2 applied
    assert (applied, stale) == (1, 3)
    assert b.strategy.get_priorities([2])[0] == 2.0
    assert b.strategy.get_priorities([0])[0] == 1.0     # new transition kept max priority
    # with a fresh generation, the same slots are accepted
    assert b.update_priorities([0, 1], [4.0, 4.0], b.inserts) == (2, 0)
    assert b.update_priorities([], [], b.inserts) == (0, 0)


def test_uniform_ignores_priorities():
    b = buffer('uniform')
    b.add(**batch(5))
    assert b.update_priorities([0, 1], [5.0, 6.0], b.inserts) == (2, 0)
    assert b.priority_stats() == {'min': 1.0, 'max': 1.0, 'mean': 1.0}


def test_strategy_instance_or_name():
    b = ReplayBuffer(8, OBS, ACT, make_strategy('lap', 8))
    assert b.strategy.name == 'lap'
    b = ReplayBuffer(8, OBS, ACT, 'rpe', priority_form='reference')
    assert b.strategy.priority_form == 'reference'


# ---------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize('name', STRATEGY_NAMES)
def test_save_load_round_trip(name, tmp_path):
    rng = np.random.default_rng(1)
    b = buffer(name, capacity=20)
    b.add(**batch(15))
    b.add(**batch(10, start=100))                       # wrapped
    s = b.sample(6, rng)
    b.update_priorities(s.indices, rng.uniform(1, 2, s.indices.size), s.generation)
    path = tmp_path / 'replay.ckpt'                    # saved at exactly this path
    b.save(path)
    with np.load(path, allow_pickle=False) as f:        # plain arrays only, no pickle
        assert all(f[k].dtype != object for k in f.files)
    other = buffer(name, capacity=20)
    other.load(path)
    assert (other.size, other.inserts, other.storage.pos) == (20, 25, 5)
    for field in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated', 'write_stamp'):
        np.testing.assert_array_equal(getattr(other.storage, field), getattr(b.storage, field))
    assert other.priority_stats() == b.priority_stats()
    x = b.sample(8, np.random.default_rng(3))
    y = other.sample(8, np.random.default_rng(3))
    np.testing.assert_array_equal(x.indices, y.indices)
    np.testing.assert_array_equal(x.weights, y.weights)


def test_load_rejects_mismatch(tmp_path):
    b = buffer('per')
    b.add(**batch(3))
    b.save(tmp_path / 'a.npz')
    with pytest.raises(ValueError, match="'per' buffer"):
        buffer('lap').load(tmp_path / 'a.npz')
    with pytest.raises(ValueError, match='capacity'):
        buffer('per', capacity=11).load(tmp_path / 'a.npz')
