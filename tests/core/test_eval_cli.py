"""rpe-eval on real short runs of both layouts, rendering, errors, and the TorchScript export.

The rpe-train runs are real (tiny nets, 600 Hopper steps). The stack run is built the way
the learner node checkpoints: ``rpe_core.training.checkpoint.save_checkpoint`` with its agent's
``state_dict()``, no buffer and ``mode: ros2-stack`` (tests/graph/test_stack_run_dir.py reads a
real stack run).
"""
import ctypes.util
import json
import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from rpe_core.cli import eval as eval_cli
from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint, save_checkpoint
from rpe_core.config import AgentConfig, TrainConfig
from rpe_core.envs import EVAL_SEED_OFFSET, evaluate, get_env_spec, make_env
from rpe_core.replay.strategies import make_strategy
from rpe_core.training.run_dir import RunDir, read_csv
from rpe_core.training.factory import make_components
from rpe_core.training.loop import train

TINY = dict(env='Hopper-v5', steps=600, start_steps=300, eval_every=300, eval_episodes=3,
            buffer_size=600, checkpoint_every=300)


def tiny_config(algo, **kw):
    return TrainConfig(algo=algo, buffer='uniform',
                       agent=AgentConfig(batch_size=32, hidden=(32, 32)), **{**TINY, **kw})


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """{algo: run dir} of two finished rpe-train runs."""
    out = {}
    for algo in ('td3', 'sac'):
        path = tmp_path_factory.mktemp(f'{algo}_run')
        train(tiny_config(algo), path, progress=False)
        out[algo] = path
    return out


def rpe_eval(capsys, *argv):
    """(exit code, stdout, stderr) of rpe-eval run in this process."""
    code = eval_cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def agent_of(config, checkpoint_dir):
    """The project's own agent, restored from a checkpoint the way rpe-train resumes."""
    spec = get_env_spec(config.env)
    _, _, agent = make_components(config, spec.obs_dim, spec.act_dim)
    agent.load_state_dict(load_checkpoint(checkpoint_dir).agent_state)
    return agent


def returns_of(agent, env_id, seed, episodes):
    _, _, returns = evaluate(lambda o: agent.act(o, explore=False, rng=None), env_id, seed,
                             episodes, seed_offset=0)
    return [float(r) for r in returns]


# --- rpe-train runs ----------------------------------------------------------------------

@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_reproduces_the_runs_last_evaluation(runs, capsys, algo):
    code, out, err = rpe_eval(capsys, runs[algo], '--episodes', 3, '--json')
    assert code == 0, err
    report = json.loads(out)
    last = read_csv(runs[algo] / RunDir.EVAL)[-1]
    assert report['step'] == int(last['step']) == 600 and report['layout'] == 'rpe-train'
    assert report['checkpoint'] == str(runs[algo] / 'checkpoints' / 'step_600')
    assert report['seed'] == 0 + EVAL_SEED_OFFSET and report['algo'] == algo
    assert report['return_mean'] == last['return_mean']          # the same protocol, exactly
    assert report['return_std'] == pytest.approx(last['return_std'], abs=1e-12)
    assert min(report['returns']) == last['return_min']
    assert max(report['returns']) == last['return_max']
    assert len(report['lengths']) == 3 and all(n >= 1 for n in report['lengths'])


def test_a_step_directory_and_a_seed(runs, capsys):
    run = runs['td3']
    [(first_step, first_dir), _] = list_checkpoints(run)
    assert first_step < 600
    code, out, err = rpe_eval(capsys, first_dir, '--episodes', 4, '--seed', 7, '--json')
    assert code == 0, err
    report = json.loads(out)
    assert report['step'] == first_step and report['seed'] == 7
    expected = returns_of(agent_of(tiny_config('td3'), first_dir), 'Hopper-v5', 7, 4)
    assert report['returns'] == expected
    assert report['return_mean'] == pytest.approx(np.mean(expected), abs=1e-12)
    assert report['return_std'] == pytest.approx(np.std(expected), abs=1e-12)
    # the final checkpoint's policy is another one
    assert returns_of(agent_of(tiny_config('td3'), run), 'Hopper-v5', 7, 4) != expected


def test_text_output_of_the_console_script(runs):
    r = subprocess.run(['rpe-eval', str(runs['sac']), '--episodes', '2'], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.strip().splitlines()
    assert lines[0].startswith(f"rpe-eval: sac/uniform on Hopper-v5 from {runs['sac']}")
    assert '(rpe-train layout, step 600, 300 updates), seed 100' in lines[0]
    assert lines[1].split() == ['episode', 'return', 'length']
    rows = [line.split() for line in lines[2:4]]
    assert [int(r[0]) for r in rows] == [0, 1]
    mean = np.mean([float(r[1]) for r in rows])
    assert lines[4].startswith('return ') and lines[4].endswith(' over 2 episodes')
    assert float(lines[4].split()[1]) == pytest.approx(mean, abs=2e-3)


def test_device(runs, capsys):
    code, out, err = rpe_eval(capsys, runs['td3'], '--episodes', 2, '--json')
    cpu = json.loads(out)
    assert code == 0 and cpu['device'] == 'cpu'
    code, out, err = rpe_eval(capsys, runs['td3'], '--episodes', 2, '--device', 'cuda',
                              '--json')
    if torch.cuda.is_available():
        assert code == 0, err
        report = json.loads(out)
        assert report['device'].startswith('cuda')
        assert all(math.isfinite(r) for r in report['returns'])
    else:      # an explicit cuda is refused, not run on the cpu
        assert code == 2 and out == ''
        assert err.startswith("rpe-eval: --device 'cuda': device 'cuda': CUDA is not available")
    code, out, err = rpe_eval(capsys, runs['td3'], '--episodes', 2, '--device', 'auto',
                              '--json')
    assert code == 0, err
    device = json.loads(out)['device']        # auto: cuda when there is one, else the cpu
    assert device.startswith('cuda') if torch.cuda.is_available() else device == 'cpu'
    code, out, err = rpe_eval(capsys, runs['td3'], '--device', 'tpu')
    assert code == 2 and err.startswith("rpe-eval: --device 'tpu': ") and out == ''


# --- the stack's layout ------------------------------------------------------------------

def stack_run(path, with_config_in_file=True):
    """A run directory as the ROS stack writes it (config.yaml + step_<N>/ without a
    buffer), and its agent."""
    from rpe_core.agents import TD3Agent
    config = tiny_config('td3', seed=3)
    run = RunDir(path, tensorboard=False)
    run.write_config({**config.to_dict(), 'meta': {'mode': 'ros2-stack'}})
    run.close()
    spec = get_env_spec(config.env)
    agent = TD3Agent(spec.obs_dim, spec.act_dim, make_strategy(config.buffer, 1),
                     config.agent, seed=config.seed)
    with torch.no_grad():   # weights unlike a fresh agent's: rpe-eval must load them
        gen = torch.Generator().manual_seed(11)
        for p in agent.actor.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen))
    agent.updates = 1234
    state = {'mode': 'ros2-stack', 'policy_version': 7, 'updates': 1234}
    if with_config_in_file:
        state['config'] = config.to_dict()
    save_checkpoint(path, 2000, agent.state_dict(), None, state)
    return config, agent


@pytest.mark.parametrize('with_config_in_file', [True, False])
def test_stack_layout(tmp_path, capsys, with_config_in_file):
    config, agent = stack_run(tmp_path, with_config_in_file)
    code, out, err = rpe_eval(capsys, tmp_path, '--episodes', 3, '--json')
    assert code == 0, err
    report = json.loads(out)
    assert report['layout'] == 'stack' and report['step'] == 2000
    assert report['updates'] == 1234 and report['seed'] == 3 + EVAL_SEED_OFFSET
    assert report['checkpoint'] == str(tmp_path / 'checkpoints' / 'step_2000')
    assert report['returns'] == returns_of(agent, config.env, 3 + EVAL_SEED_OFFSET, 3)
    # the checkpoint's agent.pt itself is accepted too
    code, out, _ = rpe_eval(capsys, tmp_path / 'checkpoints' / 'step_2000' / 'agent.pt',
                            '--episodes', 3, '--json')
    assert code == 0 and json.loads(out)['returns'] == report['returns']


def test_the_old_stack_file_alone_is_no_checkpoint(tmp_path, capsys):
    """checkpoints/learner/learner.pt, which the stack no longer writes, is not read."""
    config, agent = stack_run(tmp_path / 'new')
    old = tmp_path / 'old'
    RunDir(old, tensorboard=False).write_config(config.to_dict())
    (old / 'checkpoints' / 'learner').mkdir(parents=True)
    torch.save({'agent': agent.state_dict(), 'config': config.to_dict()},
               old / 'checkpoints' / 'learner' / 'learner.pt')
    code, out, err = rpe_eval(capsys, old, '--episodes', 1)
    assert code == 2 and 'no checkpoint (expected' in err and out == ''


# --- bad input ----------------------------------------------------------------------------

class NotWeights:
    """Unpickling it (what weights_only forbids) would create ``marker``."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (type(self.marker).touch, (self.marker,))


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, runs):
    cases = {}
    cases['missing'] = [tmp_path / 'nope']
    (tmp_path / 'empty').mkdir()
    cases['empty'] = [tmp_path / 'empty']
    garbage = save_checkpoint(tmp_path / 'garbage', 1, {}, None, {}) / 'agent.pt'
    garbage.write_bytes(b'not a checkpoint')
    cases['garbage'] = [garbage]
    pickled = save_checkpoint(tmp_path / 'pickle', 1, {}, None, {}) / 'agent.pt'
    torch.save({'agent': NotWeights(tmp_path / 'unpickled')}, pickled)
    cases['pickle'] = [pickled.parent]
    state = load_checkpoint(runs['td3']).agent_state
    cases['wrong_env'] = [save_checkpoint(
        tmp_path / 'wrong_env', 1, state, None,
        {'config': tiny_config('td3', env='Walker2d-v5').to_dict()})]
    cases['episodes'] = [runs['td3'], '--episodes', 0]
    cases['render_name'] = [runs['td3'], '--render', tmp_path / 'video.avi']
    expected = {'missing': 'no such run directory', 'empty': 'no checkpoint (expected',
                'garbage': 'loads with torch.load(weights_only=True)',
                'pickle': 'loads with torch.load(weights_only=True)',
                'wrong_env': 'checkpoint obs_dim=11 does not match td3 on Walker2d-v5 (17)',
                'episodes': '--episodes must be >= 1', 'render_name': 'must end in .mp4'}
    for name, argv in cases.items():
        code, out, err = rpe_eval(capsys, *argv)
        assert code == 2, (name, out, err)
        assert err.startswith('rpe-eval: ') and err.count('\n') == 1, (name, err)
        assert expected[name] in err, (name, err)
        assert out == '', name
    assert not (tmp_path / 'video.avi').exists()
    assert not (tmp_path / 'unpickled').exists()


# --- rendering ------------------------------------------------------------------------------

def has_library(name):
    return ctypes.util.find_library(name) is not None


def run_cli(*argv, **env):
    return subprocess.run(['rpe-eval', *map(str, argv)], capture_output=True, text=True,
                          timeout=300, env={**os.environ, **env})


def test_render_writes_the_first_episode(runs, tmp_path):
    """On a machine with libEGL the video is written; without it rpe-eval says so (exit 3)."""
    video = tmp_path / 'hopper.mp4'
    r = run_cli(runs['td3'], '--episodes', 2, '--render', video, '--width', 64,
                '--height', 48, '--json', MUJOCO_GL='egl')
    if not has_library('EGL'):
        assert r.returncode == 3 and 'libEGL is not installed' in r.stderr, r.stderr
        assert 'Traceback' not in r.stderr and not video.exists()
        return
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout)
    plain = run_cli(runs['td3'], '--episodes', 2, '--json')
    assert json.loads(plain.stdout)['returns'] == report['returns']  # rendering changes nothing
    assert report['video'] == str(video) and report['video_frames'] == report['lengths'][0] + 1
    import imageio_ffmpeg
    reader = imageio_ffmpeg.read_frames(str(video))
    meta = next(reader)
    assert tuple(meta['size']) == (64, 48) and meta['fps'] == pytest.approx(125)
    frames = [np.frombuffer(f, np.uint8).reshape(48, 64, 3) for f in reader]
    assert len(frames) == report['video_frames']
    assert frames[0].std() > 0 and np.abs(frames[-1].astype(int) - frames[0]).mean() > 0.5
    assert not list(tmp_path.glob('.*tmp*'))


def test_render_names_the_missing_renderer(runs, tmp_path):
    video = tmp_path / 'hopper.mp4'
    r = run_cli(runs['td3'], '--episodes', 1, '--render', video, '--width', 64,
                '--height', 48, MUJOCO_GL='osmesa', PYOPENGL_PLATFORM='osmesa')
    if has_library('OSMesa'):
        assert r.returncode == 0 and video.stat().st_size > 0, r.stderr
        return
    assert r.returncode == 3, r.stderr
    assert r.stderr.strip().splitlines() == [
        r.stderr.strip()], 'one line, no traceback: ' + r.stderr
    assert 'no offscreen renderer: MuJoCo with MUJOCO_GL=osmesa failed' in r.stderr
    assert 'libOSMesa is not installed (Debian: apt-get install libosmesa6)' in r.stderr
    assert not video.exists() and r.stdout == ''


def test_render_names_the_missing_mp4_writer(runs, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, 'imageio_ffmpeg', None)    # as if not installed
    code, out, err = rpe_eval(capsys, runs['td3'], '--render', tmp_path / 'v.mp4')
    assert code == 3 and out == ''
    assert err.startswith('rpe-eval: --render needs the mp4 writer imageio-ffmpeg '
                          '(pip install imageio-ffmpeg)')
    assert not (tmp_path / 'v.mp4').exists()


# --- TorchScript export ---------------------------------------------------------------------

LOADER = textwrap.dedent('''
    import importlib.util, json, sys
    import numpy as np
    import torch
    assert importlib.util.find_spec('rpe_core') is None, 'rpe_core must not be importable'
    torch.set_num_threads(1)
    extra = {'meta.json': ''}
    actor = torch.jit.load(sys.argv[1], _extra_files=extra)
    obs = np.load(sys.argv[2])
    with torch.no_grad():
        batch = actor(torch.from_numpy(obs)).numpy()
        single = np.stack([actor(torch.from_numpy(o)).numpy() for o in obs])
    np.save(sys.argv[3], np.stack([batch, single]))
    print(extra['meta.json'].decode())
    print(sorted(sys.modules.keys() & {'rpe_core', 'gymnasium', 'mujoco'}))
''')


def observations(env_id, n):
    """Real observations of a random rollout, plus large ones that saturate the tanh."""
    env = make_env(env_id, seed=5)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(5)
    out = []
    while len(out) < n:
        out.append(obs)
        obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, env.action_space.shape))
        if term or trunc:
            obs, _ = env.reset()
    env.close()
    real = np.asarray(out, dtype=np.float32)
    return np.concatenate([real, 50.0 * rng.standard_normal(real.shape, dtype=np.float32)])


@pytest.mark.parametrize('algo', ['td3', 'sac'])
def test_export_runs_without_the_project(runs, tmp_path, capsys, algo):
    path = tmp_path / 'actor.pt'
    code, out, err = rpe_eval(capsys, runs[algo], '--export', path)
    assert code == 0, err
    assert out.startswith(f'rpe-eval: wrote {path}: TorchScript {algo} actor for Hopper-v5')
    obs = observations('Hopper-v5', 64)
    np.save(tmp_path / 'obs.npy', obs)
    (tmp_path / 'loader.py').write_text(LOADER)
    r = subprocess.run([sys.executable, '-I', str(tmp_path / 'loader.py'), str(path),
                        str(tmp_path / 'obs.npy'), str(tmp_path / 'actions.npy')],
                       capture_output=True, text=True, timeout=300, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    meta_line, modules_line = r.stdout.strip().splitlines()
    assert modules_line == '[]'
    meta = json.loads(meta_line)
    assert meta['algorithm'] == algo and meta['env'] == 'Hopper-v5' and meta['step'] == 600
    assert (meta['obs_dim'], meta['act_dim']) == (11, 3)
    batch, single = np.load(tmp_path / 'actions.npy')
    # the project's policy on the same observations, through the env's own action wrapper
    agent = agent_of(tiny_config(algo), runs[algo])
    env = make_env('Hopper-v5')
    expected = np.stack([env.action(a) for a in agent.act(obs, explore=False, rng=None)])
    env.close()
    assert batch.dtype == np.float32 and batch.shape == (128, 3)
    # float32 GEMMs of other shapes round differently: ~1e-6 on inputs of size ~100; a wrong
    # head, scaling or clip would be off by >= 1e-2
    np.testing.assert_allclose(batch, expected, rtol=0, atol=1e-5)
    np.testing.assert_allclose(single, expected, rtol=0, atol=1e-5)
    assert np.abs(expected).max() == pytest.approx(1.0, abs=1e-6)   # saturated rows included
    assert len(np.unique(expected.round(3), axis=0)) > 10


@pytest.mark.filterwarnings('ignore:`torch.jit.script` is deprecated:DeprecationWarning')
def test_export_maps_onto_the_env_bounds(tmp_path, capsys, runs):
    """Bounds other than [-1, 1]: an env-units actor for bounds [lo, hi] per dimension."""
    from rpe_core.agents.torchscript import env_units_actor
    agent = agent_of(tiny_config('td3'), runs['td3'])
    low, high = [-2.0, 0.0, 10.0], [2.0, 0.5, 30.0]
    scripted = torch.jit.script(env_units_actor(agent.actor, 'td3', low, high))
    obs = observations('Hopper-v5', 32)
    a = agent.act(obs, explore=False, rng=None).astype(np.float64)
    expected = np.asarray(low) + (a + 1.0) / 2.0 * (np.asarray(high) - np.asarray(low))
    got = scripted(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(got, expected.astype(np.float32), rtol=0, atol=1e-5)
    assert np.all(got >= np.float32(low)) and np.all(got <= np.float32(high))
    with pytest.raises(torch.jit.Error, match='obs_dim = 11'):
        scripted(torch.zeros(5))
    assert math.isclose(float(scripted.low[2]), 10.0)
