"""Fused twin critic == two separate MLPs; actor distributions; init."""
import math

import pytest
import torch
from torch import nn

from rpe_core.agents.nets import DeterministicActor, FusedLinear, GaussianActor, TwinCritic

torch.set_num_threads(1)
OBS, ACT, B = 5, 3, 7


def separate_critic(critic: TwinCritic, k: int) -> nn.Sequential:
    """Critic k as a plain nn.Sequential with the same weights."""
    mods = []
    for layer in [*critic.layers, critic.out]:
        lin = nn.Linear(layer.in_features, layer.out_features)
        with torch.no_grad():
            lin.weight.copy_(layer.weight[k].t())
            lin.bias.copy_(layer.bias[k, 0])
        mods += [lin, nn.ReLU()]
    return nn.Sequential(*mods[:-1])


@pytest.mark.parametrize('heads', [False, True])
def test_fused_twin_equals_two_separate_mlps(heads):
    torch.manual_seed(0)
    critic = TwinCritic(OBS, ACT, (16, 16), model_heads=heads)
    obs, act = torch.randn(B, OBS), torch.randn(B, ACT)
    q, r_hat, s_hat = critic(obs, act)
    assert q.shape == (2, B)
    for k in range(2):
        ref = separate_critic(critic, k)(torch.cat([obs, act], -1))
        assert ref.shape == (B, 1 + (1 + OBS if heads else 0))
        torch.testing.assert_close(q[k], ref[:, 0])
        if heads:
            torch.testing.assert_close(r_hat[k], ref[:, 1])
            torch.testing.assert_close(s_hat[k], ref[:, 2:])
    if heads:
        assert r_hat.shape == (2, B) and s_hat.shape == (2, B, OBS)
        q_only, r0, s0 = critic(obs, act, heads=False)
        torch.testing.assert_close(q_only, q)
        assert r0 is None and s0 is None
    else:
        assert r_hat is None and s_hat is None
    torch.testing.assert_close(critic.q1(obs, act), q[0])


def test_fused_twin_gradients_match_separate():
    torch.manual_seed(1)
    critic = TwinCritic(OBS, ACT, (8, 8), model_heads=True)
    refs = [separate_critic(critic, k) for k in range(2)]
    x = (torch.randn(B, OBS), torch.randn(B, ACT))
    q, r, s = critic(*x)
    (q.pow(2).sum() + r.sum() + s.pow(2).sum()).backward()
    for k in range(2):
        out = refs[k](torch.cat(x, -1))
        (out[:, 0].pow(2).sum() + out[:, 1].sum() + out[:, 2:].pow(2).sum()).backward()
        torch.testing.assert_close(critic.layers[0].weight.grad[k], refs[k][0].weight.grad.t())
        torch.testing.assert_close(critic.out.bias.grad[k, 0], refs[k][-1].bias.grad)


def test_fused_init_like_nn_linear():
    torch.manual_seed(0)
    layer = FusedLinear(2, 100, 50)
    bound = 1 / math.sqrt(100)
    assert layer.weight.abs().max() <= bound and layer.bias.abs().max() <= bound
    assert layer.weight.abs().max() > 0.9 * bound
    assert not torch.equal(layer.weight[0], layer.weight[1])   # independent critics


def test_deterministic_actor_range():
    actor = DeterministicActor(OBS, ACT)
    a = actor(torch.randn(50, OBS) * 100)
    assert a.shape == (50, ACT) and a.abs().max() <= 1


def test_gaussian_actor_log_prob_and_clamp():
    torch.manual_seed(0)
    actor = GaussianActor(OBS, ACT, (16, 16), -20.0, 2.0)
    obs = torch.randn(B, OBS)
    g = torch.Generator().manual_seed(3)
    a, logp = actor.sample(obs, g)
    mean, log_std = actor(obs)
    eps = torch.randn(mean.shape, generator=torch.Generator().manual_seed(3))
    u = mean + log_std.exp() * eps
    torch.testing.assert_close(a, torch.tanh(u))
    ref = (torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
           - torch.log(1 - torch.tanh(u).pow(2))).sum(-1)
    torch.testing.assert_close(logp, ref, rtol=1e-4, atol=1e-4)
    with torch.no_grad():
        actor.log_std.bias.fill_(50.0)
    assert actor(obs)[1].max() <= 2.0
