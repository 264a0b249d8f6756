"""TorchScript export of a trained actor: raw observation in, action in the env's units out.

The exported module needs only ``torch`` to run (``torch.jit.load(path)``), not rpe_core:

    actor = torch.jit.load('actor.pt')
    action = actor(torch.as_tensor(obs, dtype=torch.float32))   # (obs_dim,) or (N, obs_dim)

``forward`` is the deterministic policy followed by the affine map onto the env's action
bounds that :class:`rpe_core.envs.NormalizedActions` applies during training:

    a      = clip(tanh(mlp(obs)), -1, 1)          TD3: the actor; SAC: tanh(mean)
    a_env  = low + (a + 1) / 2 * (high - low)      computed in float64, returned as float32

The file also carries ``meta.json`` (algorithm, env id, dims, bounds, the checkpoint it
came from), readable with ``torch.jit.load(path, _extra_files={'meta.json': ''})``.
"""
from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path

import torch
from torch import nn

META_FILE = 'meta.json'


class EnvUnitsActor(nn.Module):
    """``trunk`` (Linear + ReLU layers) -> ``head`` (Linear) -> tanh -> env bounds."""

    def __init__(self, trunk: nn.Sequential, head: nn.Linear, action_low, action_high):
        super().__init__()
        self.trunk = trunk
        self.head = head
        self.obs_dim = int(head.in_features if len(trunk) == 0 else trunk[0].in_features)
        self.act_dim = int(head.out_features)
        self.register_buffer('low', torch.as_tensor(action_low, dtype=torch.float64))
        self.register_buffer('high', torch.as_tensor(action_high, dtype=torch.float64))
        if self.low.shape != (self.act_dim,) or self.high.shape != (self.act_dim,):
            raise ValueError(f'action bounds must have {self.act_dim} values, got '
                             f'{tuple(self.low.shape)} / {tuple(self.high.shape)}')

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() < 1 or obs.dim() > 2 or obs.size(-1) != self.obs_dim:
            raise ValueError('obs must have shape (obs_dim,) or (N, obs_dim) with obs_dim = '
                             + str(self.obs_dim) + ', got ' + str(obs.shape))
        a = torch.tanh(self.head(self.trunk(obs.to(torch.float32)))).clamp(-1.0, 1.0)
        a64 = a.to(torch.float64)
        return (self.low + (a64 + 1.0) * 0.5 * (self.high - self.low)).to(torch.float32)


def _linear_copy(layer: nn.Linear) -> nn.Linear:
    return copy.deepcopy(layer).to('cpu', torch.float32).requires_grad_(False)


def env_units_actor(actor, algorithm: str, action_low, action_high) -> EnvUnitsActor:
    """An :class:`EnvUnitsActor` with copies of the weights of a ``DeterministicActor``
    (td3) or the trunk and mean head of a ``GaussianActor`` (sac, deterministic mean)."""
    if algorithm == 'td3':
        hidden, head = list(actor.layers)[:-1], actor.layers[-1]
    elif algorithm == 'sac':
        hidden, head = list(actor.layers), actor.mean
    else:
        raise ValueError(f"algorithm must be 'td3' or 'sac', got {algorithm!r}")
    trunk = nn.Sequential()
    for layer in hidden:
        trunk.append(_linear_copy(layer))
        trunk.append(nn.ReLU())
    return EnvUnitsActor(trunk, _linear_copy(head), action_low, action_high).eval()


def export_actor(actor, algorithm: str, action_low, action_high, path, meta: dict) -> Path:
    """Script the actor (see the module docstring) and save it to ``path``, atomically."""
    with warnings.catch_warnings():
        # torch 2.9+ marks TorchScript deprecated in favour of torch.export; TorchScript is
        # kept because a plain ``torch.jit.load`` (also from C++ libtorch) runs it.
        warnings.simplefilter('ignore', DeprecationWarning)
        module = torch.jit.script(env_units_actor(actor, algorithm, action_low, action_high))
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.tmp')
    extra = {META_FILE: json.dumps({'algorithm': algorithm, 'obs_dim': module.obs_dim,
                                    'act_dim': module.act_dim,
                                    'action_low': [float(x) for x in action_low],
                                    'action_high': [float(x) for x in action_high],
                                    'input': 'observation, float32, (obs_dim,) or '
                                             '(N, obs_dim)',
                                    'output': "action in the env's units, float32",
                                    **meta}, sort_keys=True)}
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', DeprecationWarning)
        torch.jit.save(module, str(tmp), _extra_files=extra)
    tmp.replace(path)
    return path
