"""Deterministic evaluation episodes of a trained policy on a fresh env made by
:func:`rpe_core.envs.make_env`. By default the first reset is seeded with the run's
``seed + 100`` like the run's own evaluations, so as many episodes as the run's
``eval_episodes`` reproduce the last eval.csv row of an rpe-train run. The std is the
population std (ddof = 0), as in eval.csv. A render records the FIRST episode; it does
not change the returns."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..envs import DEFAULT_EVAL_EPISODES, EVAL_SEED_OFFSET
from .policy import EvalError, LoadedPolicy, load_policy
from .rendering import RENDER_SIZE, Mp4Recorder, make_eval_env, mp4_writer, select_render_backend


def run_episodes(policy: LoadedPolicy, env, episodes: int, seed: int,
                 recorder: Mp4Recorder | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(returns, lengths) of ``episodes`` deterministic episodes; the first reset uses
    ``seed`` (the protocol of rpe_core.envs.run_episodes). ``recorder`` gets episode 0."""
    import torch
    returns = np.zeros(episodes, dtype=np.float64)
    lengths = np.zeros(episodes, dtype=np.int64)
    with torch.inference_mode():
        for ep in range(episodes):
            obs, _ = env.reset(seed=seed if ep == 0 else None)
            record = recorder is not None and ep == 0
            if record:
                recorder.add(env.render())
            total, n, done = 0.0, 0, False
            while not done:
                obs, reward, terminated, truncated, _ = env.step(
                    policy.act(np.asarray(obs, dtype=np.float32)))
                total += float(reward)
                n += 1
                done = terminated or truncated
                if record:
                    recorder.add(env.render())
            returns[ep], lengths[ep] = total, n
    return returns, lengths


def evaluate_run(path, episodes: int = DEFAULT_EVAL_EPISODES, seed: int | None = None,
                 render: Path | None = None, device: str = 'cpu',
                 width: int = RENDER_SIZE, height: int = RENDER_SIZE) -> dict:
    """Evaluate the policy of ``path``; returns the report that ``--json`` prints."""
    if render is not None:
        if Path(render).suffix.lower() != '.mp4':
            raise EvalError(f'--render: {render}: the file name must end in .mp4')
        if not Path(render).parent.is_dir():
            raise EvalError(f'--render: {Path(render).parent}: no such directory')
        mp4_writer()              # fail before any work when the writer is missing
        select_render_backend()
    policy = load_policy(path, device=device)
    c = policy.config
    seed = c.seed + EVAL_SEED_OFFSET if seed is None else int(seed)
    from ..envs import env_options
    env = make_eval_env(c.env, seed, render is not None, width, height, env_options(c))
    recorder = None
    try:
        if render is not None:
            fps = int(env.metadata.get('render_fps') or 30)
            recorder = Mp4Recorder(Path(render), fps)
        returns, lengths = run_episodes(policy, env, episodes, seed, recorder)
        if recorder is not None:
            recorder.close()
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    finally:
        env.close()
    return {
        'run': str(path), 'checkpoint': str(policy.checkpoint), 'layout': policy.layout,
        'algo': c.algo, 'buffer': c.buffer, 'env': c.env, 'step': policy.step,
        'updates': policy.updates, 'device': str(policy.agent.device), 'seed': seed,
        'episodes': int(episodes),
        'return_mean': float(np.mean(returns)), 'return_std': float(np.std(returns)),
        'returns': [float(r) for r in returns], 'lengths': [int(n) for n in lengths],
        'video': str(render) if render is not None else None,
        'video_frames': recorder.frames if recorder is not None else None,
    }
