"""``rpe-eval``: evaluate (or export) the trained policy of a run directory.

    rpe-eval RUN [--episodes N] [--seed S] [--render out.mp4] [--device D] [--json]
    rpe-eval RUN --export actor.pt

RUN is a run directory of either kind, rpe-train's or the ROS stack's, or one checkpoint
inside it: both write ``RUN/checkpoints/step_<N>/agent.pt`` + ``state.json`` + ``latest``
(rpe_core.training.checkpoint; the stack's ``state.json`` says ``mode: ros2-stack``). Files are read with
``torch.load(weights_only=True)`` only. The actor is rebuilt from the checkpoint's own config
(else ``RUN/config.yaml``) and acts deterministically (TD3: mu(s); SAC: tanh(mean)) on a
fresh env made by :func:`rpe_core.envs.make_env`. By default the first reset is seeded
with the run's ``seed + 100`` like the run's own evaluations, so ``--episodes`` equal to
the run's ``eval_episodes`` reproduces the last eval.csv row of an rpe-train run.
The std is the population std (ddof = 0), as in eval.csv.

``--render out.mp4`` records the FIRST episode with MuJoCo's offscreen renderer
(``MUJOCO_GL``, default ``egl``) and the imageio-ffmpeg writer; it does not change the
returns. Where either is missing rpe-eval names what is missing and exits 3.

``--export actor.pt`` writes a TorchScript actor (rpe_core.agents.torchscript) and evaluates nothing.

Exit codes: 0 done; 2 bad arguments or an unreadable run; 3 no renderer / mp4 writer.
"""
from __future__ import annotations

import argparse
import ctypes.util
import dataclasses
import json
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..training.checkpoint import latest_checkpoint
from ..envs import EVAL_SEED_OFFSET, DEFAULT_EVAL_EPISODES
from ..training.run_dir import STACK_MODE

RENDER_BACKEND = 'egl'      # MUJOCO_GL when unset: headless, no display needed
RENDER_SIZE = 480
EXIT_BAD_INPUT, EXIT_NO_RENDERER = 2, 3


class EvalError(Exception):
    """A problem with the input, reported as one line (exit 2)."""


class RendererMissing(Exception):
    """No offscreen renderer or mp4 writer here (exit 3)."""


# --- loading --------------------------------------------------------------------------

@dataclass
class LoadedPolicy:
    agent: object             # TD3Agent | SACAgent with the checkpoint's actor weights
    config: object            # TrainConfig the agent was trained with
    checkpoint: Path          # the file or directory the weights came from
    layout: str               # 'rpe-train' | 'stack' | 'offline'
    step: int | None          # env steps at the checkpoint (offline: updates; None: unknown)
    updates: int

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action in [-1, 1] (the env wrapper rescales it)."""
        return self.agent.act(obs, explore=False, rng=None)


def _torch_load(path: Path) -> dict:
    import torch
    try:
        data = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:    # truncated, not a torch file, or holds non-weight objects
        raise EvalError(f'{path}: not a checkpoint that loads with torch.load(weights_only='
                        f'True) ({type(exc).__name__})') from None
    if not isinstance(data, dict):
        raise EvalError(f'{path}: expected a dict, got {type(data).__name__}')
    return data


def _find_checkpoint(path: Path) -> Path:
    """The checkpoint directory for a run directory, a step_<N>/ directory or a file in one."""
    if path.is_file():
        path = path.parent
    if (path / 'state.json').is_file() and (path / 'agent.pt').is_file():
        return path
    if not path.is_dir():
        raise EvalError(f'{path}: no such run directory')
    found = latest_checkpoint(path)
    if found is not None:
        return found
    raise EvalError(f'{path}: no checkpoint (expected {path}/checkpoints/step_<N>/)')


def _run_dir_config(run_dir: Path) -> dict | None:
    from ..training.run_dir import RunDir, read_config
    if not (run_dir / RunDir.CONFIG).is_file():
        return None
    d = dict(read_config(run_dir))
    d.pop('meta', None)
    return d


def load_policy(path, device: str = 'cpu') -> LoadedPolicy:
    """The deterministic policy of the checkpoint at (or the latest one in) ``path``."""
    from ..config import TrainConfig

    path = Path(path)
    ckpt = _find_checkpoint(path)
    try:
        with open(ckpt / 'state.json') as fh:
            state = json.load(fh)
        step = int(state['step'])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise EvalError(f'{ckpt}/state.json: unreadable ({exc})') from None
    agent_state = _torch_load(ckpt / 'agent.pt')
    config_dict = state.get('config')
    run_dir = ckpt.parent.parent
    layout = {STACK_MODE: 'stack', 'offline': 'offline'}.get(state.get('mode'), 'rpe-train')
    if config_dict is None:
        config_dict = _run_dir_config(run_dir)
    if config_dict is None:
        raise EvalError(f'{ckpt}: the checkpoint holds no config and {run_dir}/config.yaml '
                        f'is missing')
    try:
        config = TrainConfig.from_dict(config_dict)
        config.agent = dataclasses.replace(config.agent, device=device)
    except (TypeError, ValueError) as exc:
        raise EvalError(f'{ckpt}: invalid config: {exc}') from None
    return LoadedPolicy(agent=_agent(config, agent_state, ckpt), config=config,
                        checkpoint=ckpt, layout=layout, step=step,
                        updates=int(agent_state.get('updates', 0)))


def _agent(config, agent_state: dict, ckpt: Path):
    """An agent of the run's kind with the checkpoint's actor weights (the rest unused)."""
    from ..agents import SACAgent, TD3Agent
    from ..envs import env_options, get_env_spec
    from ..replay.strategies import make_strategy

    try:
        spec = get_env_spec(config.env, **env_options(config))
    except Exception as exc:      # unknown id, or the simulator itself does not import
        raise EvalError(f'cannot make {config.env}: {type(exc).__name__}: {exc}') from None
    for key, want in (('algorithm', config.algo), ('obs_dim', spec.obs_dim),
                      ('act_dim', spec.act_dim)):
        if agent_state.get(key) != want:
            raise EvalError(f'{ckpt}: checkpoint {key}={agent_state.get(key)!r} does not match '
                            f'{config.algo} on {config.env} ({want!r})')
    if 'actor' not in agent_state:
        raise EvalError(f'{ckpt}: the checkpoint holds no actor weights')
    strategy = make_strategy(config.buffer, 1, **config.strategy_options())
    cls = TD3Agent if config.algo == 'td3' else SACAgent
    agent = cls(spec.obs_dim, spec.act_dim, strategy, config.agent, seed=config.seed)
    try:
        agent.actor.load_state_dict(agent_state['actor'])
    except RuntimeError as exc:
        raise EvalError(f'{ckpt}: actor weights do not fit the config '
                        f'(agent.hidden={list(config.agent.hidden)}): '
                        f'{str(exc).splitlines()[0]}') from None
    agent.actor.eval()
    return agent


# --- rendering ------------------------------------------------------------------------

_GL_LIBRARIES = {'egl': ('EGL', 'Debian: apt-get install libegl1 libegl-mesa0'),
                 'osmesa': ('OSMesa', 'Debian: apt-get install libosmesa6')}


def _renderer_hint(backend: str) -> str:
    if backend == 'glfw':
        return 'GLFW needs a display; set MUJOCO_GL=egl to render headless'
    if backend not in _GL_LIBRARIES:
        return f'MUJOCO_GL must be egl, osmesa or glfw, got {backend!r}'
    lib, install = _GL_LIBRARIES[backend]
    if ctypes.util.find_library(lib) is None:
        return f'lib{lib} is not installed ({install})'
    return f'lib{lib} is installed but did not give a rendering context ({install})'


def _mp4_writer():
    try:
        import imageio_ffmpeg
        imageio_ffmpeg.get_ffmpeg_exe()
    except Exception as exc:   # not installed, or its ffmpeg binary is missing
        raise RendererMissing(f'--render needs the mp4 writer imageio-ffmpeg '
                              f'(pip install imageio-ffmpeg): {exc}') from None
    return imageio_ffmpeg


class Mp4Recorder:
    """Frames of one episode -> an mp4 file, written to a temporary name then renamed."""

    def __init__(self, path: Path, fps: int):
        self.ffmpeg = _mp4_writer()
        self.path, self.fps = Path(path), int(fps)
        self.tmp = self.path.with_name(f'.{self.path.stem}.tmp{self.path.suffix}')
        self.writer = None
        self.frames = 0

    def add(self, frame: np.ndarray) -> None:
        if self.writer is None:
            h, w = frame.shape[:2]
            self.writer = self.ffmpeg.write_frames(str(self.tmp), (w, h), fps=self.fps,
                                                   macro_block_size=2, quality=7)
            self.writer.send(None)
        self.writer.send(np.ascontiguousarray(frame))
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            os.replace(self.tmp, self.path)

    def abort(self) -> None:
        if self.writer is not None:
            try:
                self.writer.close()
            except Exception:
                pass
            self.writer = None
        self.tmp.unlink(missing_ok=True)


def select_render_backend() -> str:
    """MUJOCO_GL (default egl) and PyOpenGL's platform; both are read at their first import,
    so this runs before anything imports mujoco."""
    backend = os.environ.setdefault('MUJOCO_GL', RENDER_BACKEND)
    if backend in ('egl', 'osmesa'):
        os.environ.setdefault('PYOPENGL_PLATFORM', backend)
    try:
        import mujoco  # noqa: F401  (loads the GL backend, or fails without it)
    except ImportError as exc:
        if getattr(exc, 'name', None) == 'mujoco':
            raise RendererMissing('--render needs MuJoCo (pip install mujoco)') from None
        raise RendererMissing(_render_failure(backend, exc)) from None
    except Exception as exc:
        raise RendererMissing(_render_failure(backend, exc)) from None
    return backend


def make_eval_env(env_id: str, seed: int, render: bool, width: int, height: int,
                  options: dict | None = None):
    """The evaluation env; with ``render`` an rgb_array env whose first frame rendered.
    ``options``: make_env's env_kwargs, gym_packages and wrappers (envs.env_options)."""
    from ..envs import make_env
    options = options or {}
    if not render:
        return make_env(env_id, seed=seed, **options)
    backend = select_render_backend()
    try:
        env = make_env(env_id, seed=seed, render_mode='rgb_array', width=width, height=height,
                       **options)
    except ValueError as exc:
        raise EvalError(str(exc)) from None
    except TypeError:    # not a MuJoCo env: no width/height keywords
        env = make_env(env_id, seed=seed, render_mode='rgb_array', **options)
    except Exception as exc:
        raise RendererMissing(_render_failure(backend, exc)) from None
    try:
        env.reset(seed=seed)
        frame = env.render()
    except Exception as exc:
        env.close()
        raise RendererMissing(_render_failure(backend, exc)) from None
    if not isinstance(frame, np.ndarray) or frame.ndim != 3:
        env.close()
        raise RendererMissing(f'{env_id} rendered no rgb frame ({type(frame).__name__})')
    return env


def _render_failure(backend: str, exc: Exception) -> str:
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return (f'no offscreen renderer: MuJoCo with MUJOCO_GL={backend} failed '
            f'({type(exc).__name__}: {text}); {_renderer_hint(backend)}')


# --- evaluation ------------------------------------------------------------------------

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
        _mp4_writer()              # fail before any work when the writer is missing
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


def export_run(path, out) -> dict:
    """Write the TorchScript actor of ``path`` to ``out``; returns what was written."""
    from .. import __version__
    from ..envs import env_options, get_env_spec
    from ..agents.torchscript import export_actor

    policy = load_policy(path)
    c = policy.config
    spec = get_env_spec(c.env, **env_options(c))
    meta = {'env': c.env, 'buffer': c.buffer, 'checkpoint': str(policy.checkpoint),
            'layout': policy.layout, 'step': policy.step, 'updates': policy.updates,
            'rpe_core_version': __version__}
    if not Path(out).parent.is_dir():
        raise EvalError(f'--export: {Path(out).parent}: no such directory')
    export_actor(policy.agent.actor, c.algo, spec.action_low, spec.action_high, out, meta)
    return {'export': str(out), 'algo': c.algo, 'env': c.env, 'obs_dim': spec.obs_dim,
            'act_dim': spec.act_dim, 'checkpoint': str(policy.checkpoint),
            'layout': policy.layout, 'step': policy.step, 'updates': policy.updates}


# --- CLI ---------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog='rpe-eval',
        description="Evaluate the trained policy of a run directory (rpe-train's or the ROS "
                    "stack's), or export its actor as TorchScript.")
    ap.add_argument('run', metavar='RUN', help='run directory, or one checkpoint in it')
    ap.add_argument('--episodes', type=int, default=DEFAULT_EVAL_EPISODES,
                    help=f'deterministic episodes (default {DEFAULT_EVAL_EPISODES})')
    ap.add_argument('--seed', type=int, help="seed of the first reset (default: the run's "
                    f'seed + {EVAL_SEED_OFFSET}, as in its own evaluations)')
    ap.add_argument('--render', metavar='OUT.mp4', type=Path,
                    help='record the first episode to an mp4 (MuJoCo offscreen, MUJOCO_GL, '
                         f'default {RENDER_BACKEND})')
    ap.add_argument('--width', type=int, default=RENDER_SIZE, help='video width (px)')
    ap.add_argument('--height', type=int, default=RENDER_SIZE, help='video height (px)')
    ap.add_argument('--device', default='cpu', help='cpu | cuda | cuda:N | auto')
    ap.add_argument('--threads', type=int, default=1,
                    help='torch CPU threads (default 1, as rpe-train)')
    ap.add_argument('--json', action='store_true', help='print one JSON object')
    ap.add_argument('--export', metavar='ACTOR.pt', type=Path,
                    help='write the actor as TorchScript (obs -> action in env units) and '
                         'evaluate nothing')
    return ap


def _print_report(r: dict) -> None:
    where = f"step {r['step']}, " if r['step'] is not None else ''
    print(f"rpe-eval: {r['algo']}/{r['buffer']} on {r['env']} from {r['checkpoint']} "
          f"({r['layout']} layout, {where}{r['updates']} updates), seed {r['seed']}")
    print(f"{'episode':>7}  {'return':>12}  {'length':>6}")
    for i, (ret, n) in enumerate(zip(r['returns'], r['lengths'])):
        print(f'{i:>7}  {ret:>12.3f}  {n:>6}')
    print(f"return {r['return_mean']:.3f} ± {r['return_std']:.3f} over {r['episodes']} "
          f'episodes')
    if r['video']:
        print(f"video: {r['video']} ({r['video_frames']} frames, episode 0)")


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        print('rpe-eval: --episodes must be >= 1', file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.width < 2 or args.height < 2:
        print('rpe-eval: --width and --height must be >= 2', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        import torch
        from ..agents import resolve_device
        torch.set_num_threads(max(1, int(args.threads)))
        device = str(resolve_device(args.device))
    except (RuntimeError, ValueError) as exc:
        print(f'rpe-eval: --device {args.device!r}: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        if args.export is not None:
            report = export_run(args.run, args.export)
        else:
            report = evaluate_run(args.run, args.episodes, args.seed, args.render, device,
                                  args.width, args.height)
    except EvalError as exc:
        print(f'rpe-eval: {exc}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except RendererMissing as exc:
        print(f'rpe-eval: {exc}', file=sys.stderr)
        return EXIT_NO_RENDERER
    if args.json:
        print(json.dumps(report))
    elif args.export is not None:
        print(f"rpe-eval: wrote {report['export']}: TorchScript {report['algo']} actor for "
              f"{report['env']} (obs {report['obs_dim']} -> action {report['act_dim']} in the "
              f"env's units) from {report['checkpoint']}")
    else:
        if not all(math.isfinite(x) for x in report['returns']):
            print('rpe-eval: warning: non-finite returns', file=sys.stderr)
        _print_report(report)
    return 0


if __name__ == '__main__':
    sys.exit(main())
