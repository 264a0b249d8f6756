"""Offline-RL exports of a bag recorded from real Pendulum-v1 episodes (action bounds
[-2, 2], so the env's units differ from the bag's normalised [-1, 1]): D4RL keys and a
Minari dataset that minari.load_dataset reads from $MINARI_DATASETS_PATH."""
from __future__ import annotations

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

HERE = pathlib.Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE))

from rpe_core import bags  # noqa: E402
from test_bag_io import _serialize  # noqa: E402

ENV_ID = 'Pendulum-v1'        # 200-step episodes (time limit), Box(-2, 2) actions
K = 4


def _sim(seed: int, steps: int):
    """``steps`` real env steps with random normalised actions: per-step arrays."""
    from rpe_core.envs import make_env
    env = make_env(ENV_ID, seed=seed)
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated')}
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        a = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        nxt, r, term, trunc, _ = env.step(a)
        for k, v in zip(rows, (obs, a, r, nxt, term, trunc)):
            rows[k].append(np.asarray(v))
        obs = env.reset()[0] if term or trunc else nxt
    env.close()
    return {k: np.asarray(v, np.float32 if k not in ('terminated', 'truncated') else np.uint8)
            for k, v in rows.items()}


def _msg(d, lo, sim_id):
    from rpe_interfaces.msg import Transitions
    m = Transitions(env_id=ENV_ID, sim_id=sim_id, obs_dim=3, act_dim=1, count=K)
    m.episode_id = np.zeros(K, np.uint64)
    m.step_index = np.arange(K, dtype=np.uint32)
    m.obs = d['obs'][lo:lo + K].ravel()
    m.action = d['action'][lo:lo + K].ravel()
    m.reward = d['reward'][lo:lo + K]
    m.next_obs = d['next_obs'][lo:lo + K].ravel()
    m.terminated = d['terminated'][lo:lo + K].tolist()
    m.truncated = d['truncated'][lo:lo + K].tolist()
    return m


@pytest.fixture(scope='module')
def pendulum_bag(tmp_path_factory):
    """Two sims of 300 steps each, their messages interleaved as a recorder sees them:
    per sim one finished episode (200 steps, truncated) and one unfinished (100 steps)."""
    path = tmp_path_factory.mktemp('export') / 'pendulum'
    sims = [_sim(1, 300), _sim(2, 300)]
    w = bags.BagWriter(path, chunk_size=8192)
    w.open()
    conn = w.add_topic('/transitions', bags.TRANSITIONS)
    t = 0
    for lo in range(0, 300, K):
        for i, d in enumerate(sims):
            t += 1
            w.write(conn, 1_000_000 + t, _serialize(_msg(d, lo, f'sim{i}')))
    w.close()
    return path, sims


def test_d4rl_export_writes_actions_in_env_units(pendulum_bag, tmp_path):
    path, sims = pendulum_bag
    out = tmp_path / 'p.npz'
    rep = bags.export_d4rl(path, out)
    assert rep.loaded == 600
    data, _, _ = bags.load_transitions(path)
    with np.load(out, allow_pickle=False) as f:
        assert str(f['action_units']) == 'env'
        np.testing.assert_array_equal(f['action_low'], [-2.0])
        np.testing.assert_array_equal(f['action_high'], [2.0])
        # Pendulum: a_env = -2 + (a + 1) / 2 * 4 = 2 a
        np.testing.assert_allclose(f['actions'], 2.0 * data.action, rtol=0, atol=1e-6)
        assert np.abs(f['actions']).max() > 1.5      # really outside [-1, 1]
        np.testing.assert_array_equal(f['observations'], data.obs)
    # the recorded [-1, 1] actions on request, and the file says so
    out2 = tmp_path / 'n.hdf5'
    bags.export_d4rl(path, out2, actions='normalised')
    import h5py
    with h5py.File(out2) as h5:
        assert h5.attrs['action_units'] == 'normalised'
        np.testing.assert_array_equal(h5['actions'][()], data.action)


def test_split_episodes_separates_interleaved_sims(pendulum_bag):
    path, sims = pendulum_bag
    data, _, _ = bags.load_transitions(path)
    episodes, unfinished = bags.split_episodes(data.obs, data.next_obs, data.terminated,
                                               data.truncated)
    assert [len(e) for e in episodes] == [200, 200, 100, 100] and unfinished == 2
    for e in episodes:
        np.testing.assert_array_equal(data.obs[e[1:]], data.next_obs[e[:-1]])
    np.testing.assert_array_equal(data.obs[episodes[0]], sims[0]['obs'][:200])
    np.testing.assert_array_equal(data.obs[episodes[3]], sims[1]['obs'][200:])


def test_minari_export_cli_and_load_dataset(pendulum_bag, tmp_path, monkeypatch):
    path, sims = pendulum_bag
    root = tmp_path / 'minari'
    env = {'MINARI_DATASETS_PATH': str(root)}
    r = subprocess.run([str(REPO / 'scripts' / 'with-env'), 'ros2', 'run', 'rpe_replay_node',
                        'bag_tool', 'export', str(path), '--format', 'minari',
                        '--dataset-id', 'rpe/pendulum-test-v0'],
                       capture_output=True, text=True, timeout=180, cwd=REPO,
                       env={**os.environ, **env})
    assert r.returncode == 0, r.stdout + r.stderr
    assert '4 episodes (2 unfinished' in r.stdout and 'env units' in r.stdout, r.stdout
    assert (root / 'rpe' / 'pendulum-test-v0').is_dir()
    monkeypatch.setenv('MINARI_DATASETS_PATH', str(root))
    import minari
    ds = minari.load_dataset('rpe/pendulum-test-v0')
    assert ds.total_episodes == 4 and ds.total_steps == 600
    assert ds.spec.env_spec.id == ENV_ID
    assert ds.action_space.low.tolist() == [-2.0] and ds.action_space.high.tolist() == [2.0]
    eps = list(ds.iterate_episodes())
    first = eps[0]                       # sim 0's finished episode
    d0 = sims[0]
    np.testing.assert_array_equal(first.observations,
                                  np.concatenate([d0['obs'][:200], d0['next_obs'][199:200]]))
    np.testing.assert_allclose(first.actions, 2.0 * d0['action'][:200], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(first.rewards, d0['reward'][:200])
    assert first.truncations[-1] and not first.truncations[:-1].any()
    assert not first.terminations.any()
    assert all(e.truncations[-1] for e in eps[2:])      # unfinished ones end truncated
    # the same id again: a clear error, the dataset is kept
    r = subprocess.run([str(REPO / 'scripts' / 'with-env'), 'ros2', 'run', 'rpe_replay_node',
                        'bag_tool', 'export', str(path), '--format', 'minari',
                        '--dataset-id', 'rpe/pendulum-test-v0'],
                       capture_output=True, text=True, timeout=180, cwd=REPO,
                       env={**os.environ, **env})
    assert r.returncode == 1 and 'already exists' in r.stderr and 'Traceback' not in r.stderr
    assert minari.load_dataset('rpe/pendulum-test-v0').total_steps == 600
    # usage errors exit 2
    r = subprocess.run([str(REPO / 'scripts' / 'with-env'), 'ros2', 'run', 'rpe_replay_node',
                        'bag_tool', 'export', str(path), '--format', 'minari'],
                       capture_output=True, text=True, timeout=180, cwd=REPO,
                       env={**os.environ, **env})
    assert r.returncode == 2 and '--dataset-id' in r.stderr


def test_export_needs_the_env_for_its_units(tmp_path):
    from pub_transitions import make_msg
    w = bags.BagWriter(tmp_path / 'b')
    w.open()
    c = w.add_topic('/transitions', bags.TRANSITIONS)
    w.write(c, 1, _serialize(make_msg(0, 0, 2, 3, 1, env_id='NoSuchEnv-v0')))
    w.close()
    with pytest.raises(bags.BagError, match="cannot make env 'NoSuchEnv-v0'.*normalised"):
        bags.export_d4rl(tmp_path / 'b', tmp_path / 'x.npz')
    assert not (tmp_path / 'x.npz').exists()
    assert bags.export_d4rl(tmp_path / 'b', tmp_path / 'x.npz', actions='normalised').loaded == 2
