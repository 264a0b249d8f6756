"""Networks: the fused twin critic (plain or EMCN/MaCN with model heads) and the actors.

``TwinCritic`` holds the two critics' weights stacked as (2, in, out) tensors, so one
batched matmul (``torch.baddbmm``) runs both critics per layer instead of two small
GEMMs and twice the Python/autograd overhead. Each critic on its own is exactly
    MLP(obs ++ act -> 256 -> 256, ReLU) -> Linear(1 [+ 1 + obs_dim])
split into Q(s,a), predicted reward R(s,a) and predicted absolute next state T(s,a).

Every network returns fp32 outputs, also when it runs under a bf16 autocast
(``agent.precision: bf16``), so the losses, targets and priorities are fp32 either way.
Under bf16 the hidden layers run in bf16 and the output layers in fp32 (``fp32_out``).
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn


def fp32_out(fn, *xs: torch.Tensor) -> torch.Tensor:
    """``fn(*xs)`` in fp32, also under a bf16 autocast: how the output layers run. A bf16
    output keeps 8 significant bits: a step of 1-2 at Q ~ 300, as large as a TD error, and
    of ~0.01 at a reward of 3, where RPE-PER's priorities are ~0.04 (Hopper). Costs one
    small matmul per network; outside an autocast it is ``fn(*xs)`` itself."""
    device = xs[0].device.type
    if not torch.is_autocast_enabled(device):
        return fn(*xs)
    with torch.autocast(device, enabled=False):
        return fn(*(x.float() for x in xs))


class FusedLinear(nn.Module):
    """``n`` independent linear layers evaluated in one batched matmul.

    weight: (n, in, out), bias: (n, 1, out). Input (n, B, in) -> output (n, B, out); an
    input of shape (B, in) is shared by all ``n`` layers. Each slice is initialised like
    ``nn.Linear`` (kaiming-uniform a=sqrt(5) == U(-1/sqrt(in), 1/sqrt(in)); same for bias).
    """

    def __init__(self, n: int, in_features: int, out_features: int):
        super().__init__()
        self.n, self.in_features, self.out_features = n, in_features, out_features
        self.weight = nn.Parameter(torch.empty(n, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(n, 1, out_features))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        bound = 1.0 / math.sqrt(self.in_features)
        with torch.no_grad():
            for k in range(self.n):
                # exactly what nn.Linear does, on its (out, in) layout
                w = torch.empty(self.out_features, self.in_features)
                nn.init.kaiming_uniform_(w, a=math.sqrt(5))
                self.weight[k].copy_(w.t())
                self.bias[k].uniform_(-bound, bound)

    @classmethod
    def from_tensors(cls, weight: torch.Tensor, bias: torch.Tensor) -> 'FusedLinear':
        """A FusedLinear holding copies of ``weight`` (n, in, out) and ``bias`` (n, 1, out),
        without drawing an initialisation (no random numbers are consumed)."""
        layer = cls.__new__(cls)
        nn.Module.__init__(layer)
        layer.n, layer.in_features, layer.out_features = weight.shape
        layer.weight = nn.Parameter(weight.detach().clone().contiguous())
        layer.bias = nn.Parameter(bias.detach().clone().reshape(layer.n, 1, -1).contiguous())
        return layer

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.expand(self.n, *x.shape)        # shared input, no copy
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f'n={self.n}, in_features={self.in_features}, out_features={self.out_features}'


class TwinCritic(nn.Module):
    """Two critics in one module. ``forward(obs, act)`` returns

    q (2, B), r_hat (2, B) or None, s_hat (2, B, obs_dim) or None
    (None when ``model_heads`` is False).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256), model_heads: bool = False):
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.model_heads = bool(model_heads)
        self.out_dim = 1 + (1 + self.obs_dim if self.model_heads else 0)
        sizes = [self.obs_dim + self.act_dim, *hidden]
        self.layers = nn.ModuleList(FusedLinear(2, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = FusedLinear(2, sizes[-1], self.out_dim)

    def features(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        h = torch.cat([obs, act], dim=-1)
        for layer in self.layers:
            h = torch.relu_(layer(h))             # in place: baddbmm's output is not saved
        return h                                                    # (2, B, hidden)

    def forward(self, obs: torch.Tensor, act: torch.Tensor, heads: bool = True):
        h = self.features(obs, act)
        if not (heads and self.model_heads):
            # Q column only (targets and actor losses need no model heads)
            q = fp32_out(lambda h: torch.baddbmm(self.out.bias[:, :, :1], h,
                                                 self.out.weight[:, :, :1]), h)
            return q.squeeze(-1), None, None
        y = fp32_out(self.out, h)                                   # (2, B, out_dim)
        return y[..., 0], y[..., 1], y[..., 2:]

    def q1(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q of the first critic only, (B,): TD3's actor loss (Fujimoto 2018) uses Q1."""
        h = torch.cat([obs, act], dim=-1)
        for layer in self.layers:
            h = torch.relu_(torch.addmm(layer.bias[0], h, layer.weight[0]))
        return fp32_out(lambda h: torch.addmm(self.out.bias[0, :, :1], h,
                                              self.out.weight[0, :, :1]), h).squeeze(-1)


def _mlp_layers(in_dim: int, hidden, out_dim: int | None) -> nn.ModuleList:
    sizes = [in_dim, *hidden] + ([out_dim] if out_dim is not None else [])
    return nn.ModuleList(nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:]))


class DeterministicActor(nn.Module):
    """TD3 actor: MLP(obs -> 256 -> 256 -> act), ReLU, tanh output in [-1, 1].

    Parameter names are ``layers.{i}.weight`` / ``layers.{i}.bias``; the last layer is the
    output. ``NumpyPolicy`` relies on this naming.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256)):
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.layers = _mlp_layers(self.obs_dim, hidden, self.act_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = obs
        for layer in self.layers[:-1]:
            h = torch.relu_(layer(h))             # in place: a linear's output is not saved
        return torch.tanh(fp32_out(self.layers[-1], h))


LOG_2 = math.log(2.0)


def tanh_gaussian(mean: torch.Tensor, log_std: torch.Tensor, eps: torch.Tensor):
    """a = tanh(u), u = mean + exp(log_std) eps, and log pi(a|s) summed over the last axis:
    log N(u; mean, std) - sum log(1 - tanh(u)^2), the latter in the stable form
    2 (log 2 - u - softplus(-2u)). Any leading axes."""
    u = mean + log_std.exp() * eps
    action = torch.tanh(u)
    # log N(u; mean, std) summed over action dims
    log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    # tanh change of variables
    log_prob = log_prob - (2.0 * (LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)
    return action, log_prob


class GaussianActor(nn.Module):
    """SAC actor: trunk MLP(obs -> 256 -> 256, ReLU), heads ``mean`` and ``log_std``.

    a = tanh(u), u ~ N(mean, exp(log_std)^2), log_std clamped to [log_std_min, log_std_max];
    log pi(a|s) = log N(u) - sum log(1 - tanh(u)^2), the latter in the stable form
    2 (log 2 - u - softplus(-2u)). Names: ``layers.{i}.*``, ``mean.*``, ``log_std.*``.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden=(256, 256),
                 log_std_min: float = -20.0, log_std_max: float = 2.0):
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        self.layers = _mlp_layers(self.obs_dim, hidden, None)
        self.mean = nn.Linear(hidden[-1], self.act_dim)
        self.log_std = nn.Linear(hidden[-1], self.act_dim)

    def forward(self, obs: torch.Tensor):
        """(mean, log_std) of the pre-tanh Gaussian."""
        h = obs
        for layer in self.layers:
            h = torch.relu_(layer(h))
        log_std = fp32_out(self.log_std, h).clamp(self.log_std_min, self.log_std_max)
        return fp32_out(self.mean, h), log_std

    def sample(self, obs: torch.Tensor, generator: torch.Generator | None = None):
        """Reparameterised sample: (action in [-1, 1] (B, A), log_prob (B,))."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        return tanh_gaussian(mean, log_std, eps)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        mean, _ = self(obs)
        return torch.tanh(mean)
