"""Export a bag's transitions as an offline-RL dataset: D4RL keys (.hdf5 / .npz) or Minari.

Actions: a bag holds the agents' normalised actions in [-1, 1]. Both exports write them
in the env's own units by default, ``a_env = low + (a + 1) / 2 * (high - low)`` with the
bounds of the env's action space: the map the env wrapper applies when the agent acts
(``rpe_core.envs.action_to_env``). ``actions='normalised'`` writes the [-1, 1] actions as
recorded. Each file says which it holds.
"""
from __future__ import annotations

import pathlib
import warnings

import numpy as np

from .errors import BagError
from .load import LoadReport, load_transitions

ACTION_UNITS = ('env', 'normalised')


def _actions(data, env_id: str, units: str):
    """(actions float32, EnvSpec or None) in the requested units."""
    if units not in ACTION_UNITS:
        raise ValueError(f'actions must be one of {ACTION_UNITS}, got {units!r}')
    if units == 'normalised' or len(data) == 0:
        return data.action.astype(np.float32, copy=False), None
    from ..envs import action_to_env, get_env_spec
    try:
        spec = get_env_spec(env_id)
    except Exception as exc:  # noqa: BLE001 - any failure to make the env: say which
        raise BagError(f'cannot make env {env_id!r} to scale the actions to its units '
                       f'({exc}); export with actions "normalised" to keep the recorded '
                       '[-1, 1] actions') from None
    if spec.act_dim != data.action.shape[1]:
        raise BagError(f'{env_id} has act_dim={spec.act_dim}, the bag {data.action.shape[1]}')
    return action_to_env(data.action, spec.action_low, spec.action_high).astype(np.float32), spec


def export_d4rl(bag, out_path, obs_dim=None, act_dim=None, env_id=None,
                actions: str = 'env') -> LoadReport:
    """Write the bag's transitions as a D4RL-style dataset (.hdf5/.h5 via h5py, or .npz).

    Keys: observations, actions, rewards, next_observations (float32), terminals,
    timeouts (bool). Attributes (extra keys in .npz): env_id, source_bag, skipped,
    action_units ('env' or 'normalised'), action_low/action_high (the env's bounds).
    """
    out_path = pathlib.Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in ('.hdf5', '.h5', '.npz'):
        raise ValueError(f'{out_path}: use a .hdf5, .h5 or .npz file name')
    data, priorities, report = load_transitions(bag, obs_dim, act_dim, env_id)
    action, spec = _actions(data, report.env_id, actions)
    arrays = {'observations': data.obs, 'actions': action, 'rewards': data.reward,
              'next_observations': data.next_obs,
              'terminals': data.terminated.astype(bool),
              'timeouts': data.truncated.astype(bool)}
    if priorities is not None:
        arrays['infos/priorities'] = priorities
    attrs = {'env_id': report.env_id, 'source_bag': str(bag), 'skipped': report.skipped,
             'action_units': actions}
    if spec is not None:
        attrs['action_low'] = np.asarray(spec.action_low, np.float32)
        attrs['action_high'] = np.asarray(spec.action_high, np.float32)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    if suffix in ('.hdf5', '.h5'):
        import h5py
        with h5py.File(out_path, 'w') as h5:
            for k, v in arrays.items():
                h5.create_dataset(k, data=v, compression='gzip' if v.size > 4096 else None)
            for k, v in attrs.items():
                h5.attrs[k] = v
    else:
        np.savez_compressed(out_path, **{k.replace('/', '_'): v for k, v in arrays.items()},
                            **{k: np.array(v) for k, v in attrs.items()})
    return report


def split_episodes(obs, next_obs, terminated, truncated) -> tuple[list[np.ndarray], int]:
    """Episodes as index arrays into the transitions, in the order they start; and how
    many are unfinished (the bag ends before their terminated/truncated step).

    A transition continues the open episode whose last ``next_obs`` equals its ``obs``
    (bit for bit), so the streams of several sims, interleaved in a bag, come apart; an
    episode closes at a terminated or truncated step.
    """
    obs, next_obs = np.ascontiguousarray(obs), np.ascontiguousarray(next_obs)
    done = (np.asarray(terminated) > 0) | (np.asarray(truncated) > 0)
    open_by_state, episodes = {}, []
    for t in range(done.size):
        e = open_by_state.pop(obs[t].tobytes(), None)
        if e is None:
            e = len(episodes)
            episodes.append([])
        episodes[e].append(t)
        if not done[t]:
            open_by_state[next_obs[t].tobytes()] = e
    out = [np.asarray(e, np.int64) for e in episodes]
    return out, sum(1 for e in out if not done[e[-1]])


def export_minari(bag, dataset_id: str, obs_dim=None, act_dim=None, env_id=None,
                  actions: str = 'env', description: str | None = None):
    """Write the bag's transitions as a Minari dataset ``dataset_id`` (in
    ``$MINARI_DATASETS_PATH``, else ~/.minari/datasets); ``minari.load_dataset`` reads it.

    Episodes come from :func:`split_episodes`; an unfinished episode (the bag ends in its
    middle) ends with ``truncations[-1] = True``. The dataset's env is the bag's env id
    (Minari records its spec); with ``actions='normalised'`` its action space is
    Box(-1, 1). Returns ``(LoadReport, info)``, info: dataset_id, path, episodes,
    unfinished, action_units.
    """
    data, _priorities, report = load_transitions(bag, obs_dim, act_dim, env_id)
    if len(data) == 0:
        raise BagError(f'{bag}: no transitions to export ({report.summary()})')
    action, _spec = _actions(data, report.env_id, actions)
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer
    episodes, unfinished = split_episodes(data.obs, data.next_obs, data.terminated,
                                          data.truncated)
    buffers = []
    for i, idx in enumerate(episodes):
        truncations = data.truncated[idx].astype(bool)
        terminations = data.terminated[idx].astype(bool)
        if not (truncations[-1] or terminations[-1]):
            truncations[-1] = True
        buffers.append(EpisodeBuffer(
            id=i, observations=np.concatenate([data.obs[idx], data.next_obs[idx[-1:]]]),
            actions=action[idx], rewards=data.reward[idx], terminations=terminations,
            truncations=truncations, infos={}))
    extra = {}
    if actions == 'normalised':
        extra['action_space'] = gym.spaces.Box(-1.0, 1.0, shape=(action.shape[1],),
                                               dtype=np.float32)
    with warnings.catch_warnings():     # minari asks for author, e-mail, code link: a bag has none
        warnings.filterwarnings('ignore', message='`(author|author_email|code_permalink)` is '
                                'set to None')
        dataset = minari.create_dataset_from_buffers(
            dataset_id, buffers, env=report.env_id, eval_env=report.env_id,
            algorithm_name='rpe-ros bag export',
            description=description or (
                f'Transitions of the rpe-ros bag {bag}; actions in '
                f'{"the env units" if actions == "env" else "[-1, 1] (normalised)"}.'),
            **extra)
    return report, {'dataset_id': dataset_id, 'path': str(dataset.storage.data_path),
                    'episodes': len(episodes), 'unfinished': unfinished,
                    'action_units': actions}
