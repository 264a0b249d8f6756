"""Actor weights as a flat, versioned parameter set, and a numpy-only forward to act with.

The learner publishes ``PolicyParameters`` (``actor_to_parameters``); the ROS sim node
rebuilds a ``NumpyPolicy`` from them and acts without torch.

Layouts (names in order, PyTorch shapes: weight (out, in), bias (out,)):
  td3: layers.0.weight, layers.0.bias, ..., layers.{L-1}.*   -> tanh(last layer)
  sac: layers.0.*, ..., layers.{L-1}.* (ReLU trunk), mean.*, log_std.*
       deterministic: tanh(mean); stochastic: tanh(mean + exp(clamp(log_std)) * eps)
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..reasons import bounded

_ALGORITHMS = ('td3', 'sac')
# Values a parameter set may hold (1 GiB of float32), far above any actor. Sizes are
# Python ints, checked against it: a product of uint32 dims wraps in int64 (two dims of
# 2**32 - 1 gave a negative size, and a layout of no data passed).
MAX_VALUES = 1 << 28
_LAYER = re.compile(r'^layers\.(\d+)\.(weight|bias)$')


@dataclass
class PolicyParameters:
    version: int
    algorithm: str                 # 'td3' | 'sac'
    names: list[str]
    shapes: list[tuple]
    data: np.ndarray               # flat float32, concatenation of the tensors in ``names`` order
    obs_dim: int
    act_dim: int
    log_std_min: float = -20.0     # SAC only: the actor's log-std clamp
    log_std_max: float = 2.0

    def tensors(self) -> dict[str, np.ndarray]:
        """Validate and split ``data`` into named arrays (views)."""
        validate_parameters(self)
        out, offset = {}, 0
        for name, shape in zip(self.names, self.shapes):
            n = math.prod(int(s) for s in shape)
            out[name] = self.data[offset:offset + n].reshape(shape)
            offset += n
        return out


def actor_to_parameters(actor, algorithm: str, version: int) -> PolicyParameters:
    """Flatten a ``DeterministicActor`` (td3) or ``GaussianActor`` (sac) into parameters."""
    import torch  # the learner side has torch; NumpyPolicy does not need it

    names, shapes, chunks = [], [], []
    with torch.no_grad():
        for name, p in actor.named_parameters():
            names.append(name)
            shapes.append(tuple(int(s) for s in p.shape))
            chunks.append(p.detach().to('cpu', torch.float32).reshape(-1).numpy())
    params = PolicyParameters(
        version=int(version), algorithm=algorithm, names=names, shapes=shapes,
        data=np.concatenate(chunks).astype(np.float32, copy=False),
        obs_dim=int(actor.obs_dim), act_dim=int(actor.act_dim),
        log_std_min=float(getattr(actor, 'log_std_min', -20.0)),
        log_std_max=float(getattr(actor, 'log_std_max', 2.0)))
    validate_parameters(params)
    return params


def _fail(reason: str):
    raise ValueError(f'invalid PolicyParameters: {bounded(reason)}')   # quotes its names


def validate_parameters(p: PolicyParameters) -> None:
    """Raise ValueError with the reason when ``p`` cannot describe a valid actor."""
    if not isinstance(p.version, (int, np.integer)) or isinstance(p.version, bool) or p.version < 0:
        _fail(f'version must be an int >= 0, got {p.version!r}')
    if p.algorithm not in _ALGORITHMS:
        _fail(f'algorithm must be one of {_ALGORITHMS}, got {p.algorithm!r}')
    for dim_name in ('obs_dim', 'act_dim'):
        d = getattr(p, dim_name)
        if not isinstance(d, (int, np.integer)) or isinstance(d, bool) or d <= 0:
            _fail(f'{dim_name} must be a positive int, got {d!r}')
    if len(p.names) != len(p.shapes):
        _fail(f'{len(p.names)} names but {len(p.shapes)} shapes')
    if len(set(p.names)) != len(p.names):
        _fail('duplicate parameter names')
    data = p.data
    if not isinstance(data, np.ndarray) or data.ndim != 1:
        _fail('data must be a flat (1-D) numpy array')
    if data.dtype != np.float32:
        _fail(f'data must be float32, got {data.dtype}')
    sizes = []
    for name, shape in zip(p.names, p.shapes):
        if not all(isinstance(s, (int, np.integer)) and s > 0 for s in shape) or len(shape) not in (1, 2):
            _fail(f'{name}: bad shape {shape!r}')
        sizes.append(math.prod(int(s) for s in shape))
        if sum(sizes) > MAX_VALUES:
            _fail(f'shapes hold over {MAX_VALUES} values (the most a policy may have)')
    if sum(sizes) != data.size:
        _fail(f'shapes hold {sum(sizes)} values but data has {data.size}')
    if not np.all(np.isfinite(data)):
        _fail('data contains NaN or infinite values')
    if p.algorithm == 'sac' and not (math.isfinite(p.log_std_min) and math.isfinite(p.log_std_max)
                                     and p.log_std_min < p.log_std_max):
        _fail(f'log_std bounds must be finite with min < max, got '
              f'({p.log_std_min!r}, {p.log_std_max!r})')
    _layout(p)


def _layout(p: PolicyParameters):
    """Check the names/shapes chain; return (trunk [(W_name, b_name)], heads [(W, b)])."""
    shapes = {n: tuple(s) for n, s in zip(p.names, p.shapes)}
    layer_ids = sorted({int(m.group(1)) for n in p.names if (m := _LAYER.match(n))})
    if layer_ids != list(range(len(layer_ids))) or not layer_ids:
        _fail(f'expected layers.0 .. layers.N, got names {p.names}')
    layers = [(f'layers.{i}.weight', f'layers.{i}.bias') for i in layer_ids]
    heads = [] if p.algorithm == 'td3' else [('mean.weight', 'mean.bias'),
                                              ('log_std.weight', 'log_std.bias')]
    expected = [n for pair in layers + heads for n in pair]
    if list(p.names) != expected:
        _fail(f'for {p.algorithm} expected names {expected}, got {list(p.names)}')
    in_dim = int(p.obs_dim)
    for w, b in layers:
        ws, bs = shapes[w], shapes[b]
        if len(ws) != 2 or ws[1] != in_dim or bs != (ws[0],):
            _fail(f'{w} {ws} / {b} {bs} do not follow an input of width {in_dim}')
        in_dim = ws[0]
    if p.algorithm == 'td3':
        if in_dim != p.act_dim:
            _fail(f'last layer outputs {in_dim} values but act_dim is {p.act_dim}')
    else:
        for w, b in heads:
            if shapes[w] != (p.act_dim, in_dim) or shapes[b] != (p.act_dim,):
                _fail(f'{w} {shapes[w]} / {b} {shapes[b]} must be ({p.act_dim}, {in_dim}) / '
                      f'({p.act_dim},)')
    return layers, heads


class NumpyPolicy:
    """Numpy forward of a published actor. ``act`` returns float32 actions in [-1, 1]."""

    def __init__(self, params: PolicyParameters):
        t = params.tensors()   # validates first
        layers, heads = _layout(params)
        # W stored transposed (in, out), float32 like torch
        self.layers = [(t[w].T.copy(), t[b].copy()) for w, b in layers]
        self.heads = [(t[w].T.copy(), t[b].copy()) for w, b in heads]
        self.algorithm = params.algorithm
        self.version = int(params.version)
        self.obs_dim, self.act_dim = int(params.obs_dim), int(params.act_dim)
        self.log_std_min, self.log_std_max = float(params.log_std_min), float(params.log_std_max)

    @classmethod
    def from_parameters(cls, params: PolicyParameters) -> 'NumpyPolicy':
        return cls(params)

    def act(self, obs, deterministic: bool = True, rng: np.random.Generator | None = None,
            with_log_prob: bool = False):
        """Action(s) for obs (obs_dim,) or (N, obs_dim).

        td3: tanh(mlp(obs)) always (the caller adds exploration noise).
        sac: tanh(mean) when deterministic, else tanh(mean + std * eps), eps ~ N(0, I) from rng.
        ``with_log_prob`` (sac, stochastic): also log pi(a|s) of the tanh-Gaussian, the same
        density as ``GaussianActor.sample`` (NaN otherwise).
        """
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if x.ndim not in (1, 2) or x.shape[-1] != self.obs_dim:
            raise ValueError(f'obs must have shape ({self.obs_dim},) or (N, {self.obs_dim}), '
                             f'got {x.shape}')
        h = x[None] if single else x
        if self.algorithm == 'td3':
            for W, b in self.layers[:-1]:
                h = np.maximum(h @ W + b, 0.0)
            W, b = self.layers[-1]
            a = np.tanh(h @ W + b)
        else:
            for W, b in self.layers:
                h = np.maximum(h @ W + b, 0.0)
            (Wm, bm), (Ws, bs) = self.heads
            u = h @ Wm + bm
            if not deterministic:
                log_std = np.clip(h @ Ws + bs, self.log_std_min, self.log_std_max)
                rng = rng if rng is not None else np.random.default_rng()
                eps = rng.standard_normal(u.shape).astype(np.float32)
                u = u + np.exp(log_std) * eps
                # log N(u; mean, std) and the tanh change of variables (stable form)
                logp = (-0.5 * eps ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
                logp -= (2.0 * (np.log(2.0) - u - np.logaddexp(0.0, -2.0 * u))).sum(-1)
            a = np.tanh(u)
        a = np.clip(a, -1.0, 1.0).astype(np.float32, copy=False)
        out = a[0] if single else a
        if not with_log_prob:
            return out
        if self.algorithm == 'td3' or deterministic:
            logp = np.full(a.shape[0], np.nan, dtype=np.float32)
        logp = np.asarray(logp, dtype=np.float32)
        return out, (logp[0] if single else logp)
