"""agent.precision: bf16 autocast updates keep fp32 weights, gradients, optimiser state and
targets, and track the fp32 update closely; bad values are refused."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from rpe_core.agents import SACAgent, TD3Agent
from rpe_core.config import AgentConfig
from rpe_core.replay.buffer import ReplayBuffer
from rpe_core.replay.strategies import make_strategy

OBS, ACT, B = 6, 3, 64


def _filled_buffer(name, seed=0):
    rng = np.random.default_rng(seed)
    buf = ReplayBuffer(512, OBS, ACT, make_strategy(name, 512))
    for _ in range(300):
        buf.add(rng.standard_normal(OBS).astype(np.float32),
                rng.uniform(-1, 1, ACT).astype(np.float32), float(rng.standard_normal()),
                rng.standard_normal(OBS).astype(np.float32), False, False)
    return buf


def _run(cls, name, precision, updates=6):
    torch.set_num_threads(1)
    buf = _filled_buffer(name)
    agent = cls(OBS, ACT, buf.strategy,
                AgentConfig(hidden=(64, 64), batch_size=B, precision=precision), seed=3)
    rng = np.random.default_rng(1)
    results = []
    for _ in range(updates):
        res = agent.update(buf.sample(B, rng))
        results.append(res)
        if res.priorities is not None:
            buf.update_priorities(res.indices, res.priorities, res.generation)
    return agent, results


@pytest.mark.parametrize('cls', [TD3Agent, SACAgent])
@pytest.mark.parametrize('name', ['uniform', 'rpe'])
def test_bf16_keeps_fp32_state_and_tracks_fp32(cls, name):
    a32, r32 = _run(cls, name, 'fp32')
    a16, r16 = _run(cls, name, 'bf16')
    nets = [a16.critic, a16.critic_target, a16.actor]
    for net in nets:
        assert all(p.dtype == torch.float32 for p in net.parameters())
    for p in list(a16.critic.parameters()) + list(a16.actor.parameters()):
        assert p.grad is None or p.grad.dtype == torch.float32
    for opt in (a16.critic_opt, a16.actor_opt):
        for st in opt.state.values():
            assert all(v.dtype == torch.float32 for k, v in st.items() if k != 'step')
    # the same batches (the priorities may differ slightly; the first update is the same
    # batch for both): bf16 has ~3 significant digits, so the losses agree to a few %
    s32, s16 = r32[0].stats, r16[0].stats
    assert np.isclose(s16['critic_loss'], s32['critic_loss'], rtol=0.05), (s16, s32)
    assert np.isclose(s16['q_mean'], s32['q_mean'], rtol=0.05, atol=0.01)
    for res in r16:
        assert all(np.isfinite(v) for k, v in res.stats.items() if k.endswith('loss')
                   and not np.isnan(v))
        if res.priorities is not None:
            assert res.priorities.dtype == np.float32 and np.isfinite(res.priorities).all()
    # bf16 really ran: its parameters are not bit-equal to fp32's after the same updates
    assert not all(torch.equal(p, q) for p, q in zip(a16.critic.parameters(),
                                                     a32.critic.parameters()))
    # and they stay close (a few bf16 roundings per step, lr 3e-4)
    for p, q in zip(a16.critic.parameters(), a32.critic.parameters()):
        assert (p - q).abs().max() < 1e-2


def test_bad_precision_is_refused():
    with pytest.raises(ValueError, match='agent.precision'):
        AgentConfig(precision='fp16')


def _off_bf16_grid(x: torch.Tensor) -> float:
    """Fraction of the values that a bf16 tensor could not hold."""
    return float((x != x.bfloat16().float()).float().mean())


def test_bf16_runs_the_hidden_layers_in_bf16_and_the_output_layers_in_fp32():
    """An output in bf16 would keep 8 bits (a step of 1-2 at Q ~ 300): the networks' outputs
    under a bf16 autocast are fp32 values, yet differ from the fp32 networks' outputs
    (the hidden layers ran in bf16)."""
    from rpe_core.agents.batched_td3 import SeedCritics
    from rpe_core.agents.nets import DeterministicActor, GaussianActor, TwinCritic

    torch.manual_seed(0)
    obs, act = torch.randn(128, OBS) * 3, torch.rand(128, ACT) * 2 - 1
    critic = TwinCritic(OBS, ACT, (64, 64), model_heads=True)
    with torch.no_grad():
        critic.out.bias.add_(300.0)          # Q ~ 300, where the bf16 step is 2
    actor, gaussian = DeterministicActor(OBS, ACT, (64, 64)), GaussianActor(OBS, ACT, (64, 64))
    seeds = SeedCritics([critic, TwinCritic(OBS, ACT, (64, 64), model_heads=True)])
    outputs = {
        'critic': lambda: torch.cat([t.flatten() for t in critic(obs, act)]),
        'q only': lambda: critic(obs, act, heads=False)[0],
        'q1': lambda: critic.q1(obs, act),
        'actor': lambda: actor(obs),
        'gaussian': lambda: torch.cat(gaussian(obs)),
        'seed critics': lambda: seeds(obs.expand(2, *obs.shape), act.expand(2, *act.shape))[1],
        'seed q1': lambda: seeds.q1(obs.expand(2, *obs.shape), act.expand(2, *act.shape)),
    }
    for name, forward in outputs.items():
        with torch.no_grad():
            full = forward()
            with torch.autocast('cpu', dtype=torch.bfloat16):
                mixed = forward()
        assert mixed.dtype == torch.float32, name
        assert _off_bf16_grid(mixed) > 0.5, name
        assert not torch.equal(mixed, full), name      # the hidden layers did run in bf16
        assert torch.allclose(mixed, full, rtol=0.05, atol=0.05), name


def test_auto_is_bf16_only_where_the_hardware_has_bf16_matmuls(tmp_path):
    from rpe_core.agents.precision import resolve_precision
    cpu = torch.device('cpu')
    assert resolve_precision('auto', cpu, ['avx2', 'avx512f']) == 'fp32'
    assert resolve_precision('auto', cpu, ['avx512f', 'avx512_bf16']) == 'bf16'
    assert resolve_precision('auto', cpu, ['amx_tile', 'amx_bf16']) == 'bf16'
    assert resolve_precision('auto', torch.device('cuda')) == 'bf16'
    assert resolve_precision('fp32', cpu, ['amx_bf16']) == 'fp32'   # explicit stays
    assert resolve_precision('bf16', cpu, []) == 'bf16'
    # an agent built with auto runs (and the run records) what auto resolved to here
    agent = TD3Agent(OBS, ACT, make_strategy('uniform', 64), AgentConfig(precision='auto'), 0)
    assert agent.precision == resolve_precision('auto', cpu)
    from rpe_core.config import TrainConfig
    from rpe_core.training.loop import Trainer
    import yaml
    tr = Trainer(TrainConfig(env='Pendulum-v1', steps=10, start_steps=10, eval_every=10,
                             eval_episodes=1, buffer_size=100, checkpoint_every=0,
                             agent=AgentConfig(batch_size=16, precision='auto')),
                 tmp_path / 'r', progress=False, threads=1)
    tr.close()
    meta = yaml.safe_load((tmp_path / 'r' / 'config.yaml').read_text())['meta']
    assert meta['precision'] == agent.precision
