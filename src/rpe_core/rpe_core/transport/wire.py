"""Flat-array conversions between rpe_interfaces messages and the core's numpy types.

No ROS import: the functions read and fill the attributes of message objects the
caller passes in (rclpy classes in the nodes, plain objects in unit tests), so the
same validation runs in the nodes, the bag tools and the tests. Everything that comes
off the wire is checked here (dimensions, lengths, finiteness) and a bad message raises
``WireError`` with a short reason the node logs and counts.
"""
from __future__ import annotations

import array

import numpy as np

from rpe_core.agents.policy import PolicyParameters
from rpe_core.reasons import bounded
from rpe_core.replay.api import SampledBatch, TransitionBatch


class WireError(ValueError):
    """A message that cannot be used; ``reason`` is a short key for statistics."""

    def __init__(self, reason: str, detail: str):
        detail = bounded(detail)     # it quotes the sender's fields
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


def _array(typecode: str, dtype, values):
    """numpy -> array.array: rclpy copies an array.array of the field's typecode in one
    memcpy, but checks a numpy array element by element (12.7 ms vs 0.03 ms for the
    72k floats of a TD3 actor, measured here)."""
    a = array.array(typecode)
    a.frombytes(np.ascontiguousarray(values, dtype=dtype).tobytes())
    return a


def _a_f32(values):
    return _array('f', np.float32, values)


def _a_u8(values):
    return _array('B', np.uint8, values)


def _put_rows(msg, data) -> None:
    """The transition rows of a Transitions message or a SampleBatch response."""
    msg.obs = _a_f32(data.obs)
    msg.action = _a_f32(data.action)
    msg.reward = _a_f32(data.reward)
    msg.next_obs = _a_f32(data.next_obs)
    msg.terminated = _a_u8(np.asarray(data.terminated) != 0)
    msg.truncated = _a_u8(np.asarray(data.truncated) != 0)


def _f32(field) -> np.ndarray:
    # rclpy gives array.array('f') for float32[]: a zero-copy view.
    return np.frombuffer(field, dtype=np.float32) if len(field) else np.zeros(0, np.float32)


def _u8(field) -> np.ndarray:
    if isinstance(field, (bytes, bytearray)):
        return np.frombuffer(field, dtype=np.uint8)
    return np.asarray(field, dtype=np.uint8)


# Largest magnitude accepted in transition values: generous for any MuJoCo task, but a
# bit-flipped float (1e30) is rejected rather than stored.
MAX_ABS_VALUE = 1e6


def _expect_len(name: str, array: np.ndarray, n: int) -> None:
    if array.size != n:
        raise WireError('bad_length', f'{name} has {array.size} values, expected {n}')


# ------------------------------------------------------------------------ transitions
def fill_transitions(msg, batch: TransitionBatch, *, env_id: str, sim_id: str,
                     policy_version: int, episode_id, step_index, run_id: str = '',
                     seq: int = 0, sim_epoch: int = 0, declared_lost: int = 0,
                     log_prob=None):
    """Fill a ``Transitions`` message with the K steps of ``batch``."""
    k, obs_dim = batch.obs.shape
    msg.run_id = run_id
    msg.seq = int(seq)
    msg.sim_epoch = int(sim_epoch)
    msg.declared_lost = int(declared_lost)
    msg.log_prob = _a_f32(np.zeros(0) if log_prob is None else np.asarray(log_prob).reshape(k))
    msg.env_id = env_id
    msg.sim_id = sim_id
    msg.obs_dim = int(obs_dim)
    msg.act_dim = int(batch.action.shape[1])
    msg.count = int(k)
    msg.policy_version = int(policy_version)
    msg.episode_id = _array('Q', np.uint64, np.asarray(episode_id).reshape(k))
    msg.step_index = _array('I', np.uint32, np.asarray(step_index).reshape(k))
    _put_rows(msg, batch)
    return msg


def read_transitions(msg, *, obs_dim: int | None = None, act_dim: int | None = None,
                     env_id: str | None = None,
                     max_abs_value: float = MAX_ABS_VALUE) -> TransitionBatch:
    """Validate a ``Transitions`` message and return its steps (copies, float32).

    Every field is checked before any is used: a message that fails here must not be
    trusted for anything (its count, sim id or sequence number included).
    """
    if env_id and msg.env_id != env_id:
        raise WireError('wrong_env', f'env_id {msg.env_id!r}, this node serves {env_id!r}')
    if obs_dim is not None and msg.obs_dim != obs_dim:
        raise WireError('wrong_dims', f'obs_dim {msg.obs_dim}, expected {obs_dim}')
    if act_dim is not None and msg.act_dim != act_dim:
        raise WireError('wrong_dims', f'act_dim {msg.act_dim}, expected {act_dim}')
    k, od, ad = int(msg.count), int(msg.obs_dim), int(msg.act_dim)
    if k == 0 or od == 0 or ad == 0:
        raise WireError('empty', f'count={k} obs_dim={od} act_dim={ad}')
    obs, action = _f32(msg.obs), _f32(msg.action)
    reward, next_obs = _f32(msg.reward), _f32(msg.next_obs)
    terminated, truncated = _u8(msg.terminated), _u8(msg.truncated)
    _expect_len('obs', obs, k * od)
    _expect_len('action', action, k * ad)
    _expect_len('reward', reward, k)
    _expect_len('next_obs', next_obs, k * od)
    _expect_len('terminated', terminated, k)
    _expect_len('truncated', truncated, k)
    log_prob = _f32(msg.log_prob)
    if log_prob.size not in (0, k):
        raise WireError('bad_length', f'log_prob has {log_prob.size} values, expected 0 or {k}')
    for name, values in (('obs', obs), ('action', action), ('reward', reward),
                         ('next_obs', next_obs), ('log_prob', log_prob)):
        if not np.isfinite(values).all():
            raise WireError('non_finite', f'{name} contains NaN or inf')
        if values.size and np.abs(values).max() > max_abs_value:
            raise WireError('out_of_bounds', f'{name} has |x| > {max_abs_value:g}')
    if np.abs(action).max() > 1.0 + 1e-5:
        raise WireError('action_range', 'actions must be normalised to [-1, 1]')
    return TransitionBatch(
        obs=obs.reshape(k, od).copy(), action=action.reshape(k, ad).copy(),
        reward=reward.copy(), next_obs=next_obs.reshape(k, od).copy(),
        terminated=(terminated != 0).astype(np.float32),
        truncated=(truncated != 0).astype(np.float32))


def read_log_prob(msg) -> np.ndarray | None:
    """The per-step log-probabilities of a message ``read_transitions`` accepted."""
    log_prob = _f32(msg.log_prob)
    return log_prob.copy() if log_prob.size else None


# ------------------------------------------------------------------------ sample batch
def fill_sample_response(response, batch: SampledBatch):
    data = batch.data
    response.status = 0
    response.message = ''
    response.generation = int(batch.generation)
    response.count = len(data)
    response.obs_dim = int(data.obs.shape[1])
    response.act_dim = int(data.action.shape[1])
    response.indices = _array('q', np.int64, batch.indices)
    response.weights = _a_f32(batch.weights)
    response.roles = _a_u8(batch.roles)
    _put_rows(response, data)
    response.log_prob = _a_f32(np.zeros(0) if data.log_prob is None else data.log_prob)
    return response


def read_sample_response(response) -> SampledBatch:
    """A SampleBatch response (status OK) as a SampledBatch; WireError if malformed."""
    if response.status != 0:
        raise WireError('status', f'status {response.status}: {response.message}')
    b, od, ad = int(response.count), int(response.obs_dim), int(response.act_dim)
    obs, action = _f32(response.obs), _f32(response.action)
    reward, next_obs = _f32(response.reward), _f32(response.next_obs)
    indices = np.frombuffer(response.indices, dtype=np.int64) if b else np.zeros(0, np.int64)
    weights = _f32(response.weights)
    roles, terminated, truncated = _u8(response.roles), _u8(response.terminated), _u8(
        response.truncated)
    _expect_len('obs', obs, b * od)
    _expect_len('action', action, b * ad)
    for name, values in (('reward', reward), ('indices', indices), ('weights', weights),
                         ('roles', roles), ('terminated', terminated),
                         ('truncated', truncated)):
        _expect_len(name, values, b)
    _expect_len('next_obs', next_obs, b * od)
    log_prob = _f32(getattr(response, 'log_prob', ()))
    if log_prob.size not in (0, b):
        raise WireError('bad_length', f'log_prob has {log_prob.size} values, expected 0 or {b}')
    data = TransitionBatch(
        obs=obs.reshape(b, od), action=action.reshape(b, ad), reward=reward,
        next_obs=next_obs.reshape(b, od), terminated=terminated.astype(np.float32),
        truncated=truncated.astype(np.float32), log_prob=log_prob if log_prob.size else None)
    return SampledBatch(data=data, indices=indices.copy(), weights=weights,
                        roles=roles.copy(), generation=int(response.generation))


# ------------------------------------------------------------------------ priorities
def fill_priority_update(msg, *, strategy: str, generation: int, indices, priorities,
                         run_id: str = ''):
    msg.run_id = run_id
    msg.strategy = strategy
    msg.generation = int(generation)
    msg.indices = _array('q', np.int64, np.asarray(indices).ravel())
    msg.priorities = _a_f32(np.asarray(priorities).ravel())
    return msg


def read_priority_update(msg, *, strategy: str) -> tuple[np.ndarray, np.ndarray, int]:
    if msg.strategy != strategy:
        raise WireError('wrong_strategy', f'{msg.strategy!r} update for a {strategy!r} buffer')
    indices = (np.frombuffer(msg.indices, dtype=np.int64) if len(msg.indices)
               else np.zeros(0, np.int64))
    priorities = _f32(msg.priorities)
    if indices.size != priorities.size:
        raise WireError('bad_length',
                        f'{indices.size} indices but {priorities.size} priorities')
    return indices, priorities, int(msg.generation)


# ------------------------------------------------------------------------ policy
def fill_policy(msg, params: PolicyParameters, *, env_id: str, updates: int,
                run_id: str = ''):
    msg.run_id = run_id
    msg.version = int(params.version)
    msg.algorithm = params.algorithm
    msg.env_id = env_id
    msg.obs_dim = int(params.obs_dim)
    msg.act_dim = int(params.act_dim)
    msg.updates = int(updates)
    msg.names = list(params.names)
    msg.shape_ranks = [len(s) for s in params.shapes]
    msg.shape_dims = [int(d) for s in params.shapes for d in s]
    msg.data = _a_f32(params.data)
    msg.log_std_min = float(params.log_std_min)
    msg.log_std_max = float(params.log_std_max)
    return msg


def read_policy(msg) -> PolicyParameters:
    """Policy parameters from a message; shapes/finiteness are checked by the caller's
    ``validate_parameters`` (via NumpyPolicy), rank/dim bookkeeping here."""
    ranks = list(msg.shape_ranks)
    dims = list(msg.shape_dims)
    if len(ranks) != len(msg.names):
        raise WireError('bad_layout', f'{len(msg.names)} names but {len(ranks)} ranks')
    if sum(ranks) != len(dims):
        raise WireError('bad_layout', f'ranks sum to {sum(ranks)} but {len(dims)} dims given')
    shapes, offset = [], 0
    for r in ranks:
        shapes.append(tuple(int(d) for d in dims[offset:offset + r]))
        offset += r
    return PolicyParameters(
        version=int(msg.version), algorithm=msg.algorithm, names=list(msg.names),
        shapes=shapes, data=_f32(msg.data).copy(), obs_dim=int(msg.obs_dim),
        act_dim=int(msg.act_dim), log_std_min=float(msg.log_std_min),
        log_std_max=float(msg.log_std_max))


# ------------------------------------------------------------------------ raw CDR
# The encapsulation headers rmw writes for a plain (XCDR1) message: representation
# CDR_BE or CDR_LE, options 0. Any other first bytes are not a message rclpy decodes.
CDR_HEADERS = (b'\x00\x00\x00\x00', b'\x00\x01\x00\x00')


class _Cursor:
    """Reads XCDR1 little/big-endian fields of a serialized message (alignment is
    relative to the end of the 4-byte encapsulation header)."""

    def __init__(self, raw: bytes):
        import struct

        if bytes(raw[:4]) not in CDR_HEADERS:
            raise WireError('bad_cdr', f'encapsulation header {bytes(raw[:4]).hex()}, '
                            'not plain CDR')
        self.raw, self.pos = raw, 4
        self.end = '<' if raw[1] == 1 else '>'
        self._struct = struct

    def align(self, n: int) -> None:
        self.pos += (-(self.pos - 4)) % n

    def scalar(self, fmt: str, size: int):
        self.align(size)
        if self.pos + size > len(self.raw):
            raise WireError('bad_cdr', 'truncated')
        value = self._struct.unpack_from(self.end + fmt, self.raw, self.pos)[0]
        self.pos += size
        return value

    def string(self) -> str:
        n = self.scalar('I', 4)
        if n == 0 or self.pos + n > len(self.raw):
            raise WireError('bad_cdr', 'bad string length')
        text = self.raw[self.pos:self.pos + n - 1]
        self.pos += n
        return text.decode('utf-8', errors='replace')

    def skip_sequence(self, item: int) -> int:
        n = self.scalar('I', 4)
        if n:
            self.align(item)
        if self.pos + n * item > len(self.raw):
            raise WireError('bad_cdr', 'bad sequence length')
        self.pos += n * item
        return n


def peek_transitions_delivery(raw: bytes) -> tuple[str, str, int, int, int, int]:
    """(run_id, sim_id, seq, count, sim_epoch, declared_lost) of a serialized
    ``Transitions`` message, without decoding its arrays; WireError if malformed.

    Only the layout is checked here: whoever stores the steps validates them in full.
    """
    c = _Cursor(raw)
    c.scalar('i', 4), c.scalar('I', 4)       # header.stamp
    c.string()                               # header.frame_id
    c.string()                               # env_id
    sim_id = c.string()
    c.scalar('I', 4), c.scalar('I', 4)       # obs_dim, act_dim
    count = c.scalar('I', 4)
    c.scalar('Q', 8)                         # policy_version
    for item in (8, 4, 4, 4, 4, 4, 1, 1):    # episode_id .. truncated
        c.skip_sequence(item)
    run_id = c.string()
    seq, epoch, lost = c.scalar('Q', 8), c.scalar('Q', 8), c.scalar('Q', 8)
    c.skip_sequence(4)                       # log_prob
    c.string()                               # auth_sender (rpe_core.transport.auth)
    c.scalar('Q', 8), c.scalar('Q', 8)       # auth_epoch, auth_seq
    c.skip_sequence(1)                       # mac
    c.scalar('I', 4)                         # checksum
    if c.pos != len(raw):
        raise WireError('bad_cdr', f'{len(raw) - c.pos} bytes past the last field')
    if count == 0:
        raise WireError('empty', 'count=0')
    return run_id, sim_id, seq, count, epoch, lost


# ------------------------------------------------------------------------ checksum
# The last field of ``Transitions`` is ``uint32 checksum``: the CRC-32 of every serialized
# byte before it. A sim seals each message; consumers check it before they trust any
# field, so a corrupted message (a flipped bit that still parses, in a sim id say) is
# rejected rather than stored.
def seal_transitions(raw: bytes) -> bytes:
    """``raw`` (a serialized Transitions) with its checksum field set."""
    import zlib

    if len(raw) < 8:
        raise WireError('bad_cdr', 'too short to seal')
    crc = zlib.crc32(memoryview(raw)[:-4]) or 1   # 0 means "not sealed"
    order = 'little' if raw[1] == 1 else 'big'
    return bytes(raw[:-4]) + crc.to_bytes(4, order)


def transitions_checksum_ok(raw: bytes) -> bool | None:
    """True/False for a sealed message, None for one that carries no checksum."""
    import zlib

    if len(raw) < 8:
        return False
    order = 'little' if raw[1] == 1 else 'big'
    stored = int.from_bytes(raw[-4:], order)
    if stored == 0:
        return None
    return (zlib.crc32(memoryview(raw)[:-4]) or 1) == stored


# Any message type that ends with ``uint32 checksum`` takes the same seal.
seal = seal_transitions
checksum_ok = transitions_checksum_ok
