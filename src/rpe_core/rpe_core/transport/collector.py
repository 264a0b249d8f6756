"""Collecting experience from one Gymnasium env, ROS-free: stepping, the warm-up,
episodes, and delivery of the steps through the exactly-once ``Outbox``.

Any env with the Gymnasium interface (``reset(seed=)``, ``step(action)`` returning
``(obs, reward, terminated, truncated, info)``, a Box action space in [-1, 1] as
``rpe_core.envs.make_env`` makes it) can be collected from; nothing here knows how the
env simulates.

- ``Collector``: steps the env with a policy source. Uniform random actions in
  [-1, 1] (or the band the env declares: ``rpe_core.envs.warmup_action_bounds``) before ``start_steps`` (or while the source has no policy yet), the source's
  exploring actions after. Counts steps and episodes, returns and lengths, and keeps
  ``terminated`` (bootstrap from zero) apart from ``truncated`` (a time limit). After an
  episode's end the env is reset at the start of the next step, so a caller can save an
  exact episode boundary in between. A learner that acts for several collectors in one
  pass gives each its action: ``step(action)`` for ``observation()``.
- Policy sources: ``AgentPolicy`` (an in-process TD3/SAC agent, as ``rpe-train`` acts)
  and ``LatestPolicy`` (the newest valid actor received from a learner, as a sim acts).
- ``TransitionStream``: K steps per message (an episode's end closes a message), each
  message numbered (``seq``, ``sim_epoch``), checked before it is sent (a step the
  consumers would reject is declared lost, never sent), retained until durable, sealed
  with its checksum and handed to a ``Link``; resends after a gap or a consumer restart.
- ``StreamingCollector``: a Collector whose steps go out on a TransitionStream, paced by
  the consumers' receipts (the credit window) and the replay's sample-to-insert credit,
  starting the stream where the replay's receipts end (see ``on_flow``).
"""
from __future__ import annotations

import logging
import math
import time
from typing import NamedTuple, Protocol

import numpy as np

from . import wire
from .delivery import Outbox
from ..agents.maths import explore as explore_with_noise
from ..agents.policy import NumpyPolicy, PolicyParameters
from ..envs import warmup_action_bounds
from ..replay.api import TransitionBatch

CONSUMERS = ('replay', 'recorder')   # the sources a flow message may name


def warmup_log_prob(act_dim: int) -> float:
    """log pi(a|s) of a uniform action in [-1, 1]^act_dim."""
    return -act_dim * math.log(2.0)


def band_log_prob(low: np.ndarray, high: np.ndarray) -> float:
    """log pi(a|s) of a uniform action in the box [low, high] (the whole [-1, 1]^A:
    :func:`warmup_log_prob`'s value, exactly)."""
    if np.all(low == -1.0) and np.all(high == 1.0):
        return warmup_log_prob(low.size)
    return -float(np.sum(np.log(high - low)))


class Step(NamedTuple):
    """One env step (the field order is a Transitions message's)."""

    obs: np.ndarray
    action: np.ndarray
    reward: float
    next_obs: np.ndarray
    terminated: bool
    truncated: bool
    episode_id: int
    index: int          # the step's index within its episode
    log_prob: float     # log pi(a|s) of the acting policy; NaN where it has none


class EpisodeEnd(NamedTuple):
    episode_id: int
    episode_return: float
    length: int
    terminated: bool
    env_steps: int      # steps taken, this episode's last included


class PolicySource(Protocol):
    """Where a Collector's actions come from once the warm-up is over."""

    version: int        # the acting policy's version (0: none), stamped on messages

    def ready(self) -> bool:
        """A policy to act with exists (else the collector acts uniformly at random)."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
        """An exploring action in [-1, 1] (float32) and its log-probability (NaN if none)."""


class AgentPolicy:
    """An in-process agent's exploring actions, as ``rpe-train`` takes them:
    ``agent.act(obs, explore=True, rng)``; the log-probability only where asked for
    (``with_log_prob``: strategies that store it), NaN otherwise."""

    def __init__(self, agent, with_log_prob: bool = False):
        self.agent = agent
        self.with_log_prob = bool(with_log_prob)

    @property
    def version(self) -> int:
        return int(self.agent.updates)

    def ready(self) -> bool:
        return True

    def act(self, obs, rng):
        if self.with_log_prob:
            action, log_prob = self.agent.act(obs, explore=True, rng=rng, with_log_prob=True)
            return action, float(log_prob)
        return self.agent.act(obs, explore=True, rng=rng), float('nan')


class LatestPolicy:
    """The newest valid actor a learner published, acting with exploration: SAC samples
    its own stochastic policy (with its log-probability), TD3 adds Gaussian noise of std
    ``exploration_noise()`` (read at every action: it may change while running)."""

    def __init__(self, env_id: str, obs_dim: int, act_dim: int, exploration_noise):
        self.env_id, self.obs_dim, self.act_dim = env_id, int(obs_dim), int(act_dim)
        self.exploration_noise = exploration_noise
        self.actor: NumpyPolicy | None = None
        self.updates = 0      # the learner's updates when it published the actor

    @property
    def version(self) -> int:
        return self.actor.version if self.actor is not None else 0

    def ready(self) -> bool:
        return self.actor is not None

    def offer(self, params: PolicyParameters, env_id: str = '', updates: int = 0) -> None:
        """Act with ``params`` from now on; ValueError (and no change) unless it is newer
        than the current actor, fits this env and is valid (shapes, all finite)."""
        if self.actor is not None and params.version <= self.actor.version:
            raise ValueError(f'stale version {params.version} (have {self.actor.version})')
        if (params.obs_dim, params.act_dim) != (self.obs_dim, self.act_dim):
            raise ValueError(f'policy for obs_dim={params.obs_dim} act_dim={params.act_dim}, '
                             f'env has {self.obs_dim}/{self.act_dim}')
        if env_id and env_id != self.env_id:
            raise ValueError(f'policy for {env_id}, this sim runs {self.env_id}')
        self.actor = NumpyPolicy.from_parameters(params)   # validates shapes, finiteness
        self.updates = int(updates)

    def act(self, obs, rng):
        if self.actor.algorithm == 'sac':
            action, log_prob = self.actor.act(obs, deterministic=False, rng=rng,
                                              with_log_prob=True)
            return action, float(log_prob)
        action = self.actor.act(obs)     # TD3: the agents' own exploration rule, one seed
        action = explore_with_noise(action[None], [rng], self.exploration_noise())[0]
        return action.astype(np.float32), float('nan')


class Collector:
    """Steps ``env`` with ``policy`` (see the module docstring).

    ``rng`` (default: ``default_rng(seed)``) draws the warm-up actions and is passed to
    the policy source; a caller that draws from the same generator (rpe-train samples
    its batches with it) passes its own. The env is reset with ``seed`` at once.
    ``steps``: steps already taken (a resumed run): the warm-up counts from 0.
    """

    def __init__(self, env, policy: PolicySource, *, seed: int, start_steps: int,
                 steps: int = 0, rng: np.random.Generator | None = None):
        self.env = env
        self.policy = policy
        self.seed = int(seed)
        self.start_steps = int(start_steps)
        self.act_dim = int(np.prod(env.action_space.shape))
        # the env's declared warm-up band (a robot's safety layer), else all of [-1, 1]
        low, high = warmup_action_bounds(env)
        self.warmup_low = np.clip(low, -1.0, 1.0)
        self.warmup_high = np.clip(high, -1.0, 1.0)
        self._warmup_log_prob = band_log_prob(self.warmup_low, self.warmup_high)
        self.rng = rng if rng is not None else np.random.default_rng(self.seed)
        self.steps = int(steps)
        self.episodes = 0
        self.ep_return, self.ep_len = 0.0, 0
        self.needs_reset = False     # an episode ended: the next step resets the env
        self.begin_episode(seed=self.seed)

    @property
    def warming_up(self) -> bool:
        return self.steps < self.start_steps

    def begin_episode(self, seed: int | None = None) -> None:
        """Reset the env (with ``seed``, if given) and start counting a new episode."""
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.asarray(obs, dtype=np.float32)
        self.ep_return, self.ep_len = 0.0, 0
        self.needs_reset = False

    def cut_episode(self) -> EpisodeEnd | None:
        """End the running episode where it is, not terminated (the env was used for
        something else, e.g. an evaluation on the one robot): its steps stay as they were,
        and the next step starts a new episode from a reset. None when it had no step."""
        end = None
        if self.ep_len > 0:
            end = EpisodeEnd(self.episodes, self.ep_return, self.ep_len, False, self.steps)
            self.episodes += 1
        self.ep_return, self.ep_len = 0.0, 0
        self.needs_reset = True
        return end

    def continue_at(self, steps: int) -> None:
        """Go on as step ``steps`` of a stream another process began (a restarted or
        resumed sim): from a step > 0, a new stream of experience, reseeded by the step,
        so it does not replay the steps this process began with."""
        self.steps = int(steps)
        if self.steps:
            self.rng = np.random.default_rng([self.seed, self.steps])
            self.begin_episode(seed=self.seed + self.steps)

    def act(self) -> tuple[np.ndarray, float]:
        """The action for the current observation and its log-probability (uniform in
        the warm-up: -|A| log 2)."""
        if self.steps < self.start_steps or not self.policy.ready():
            return (self.rng.uniform(self.warmup_low, self.warmup_high,
                                     size=self.act_dim).astype(np.float32),
                    self._warmup_log_prob)
        return self.policy.act(self.obs, self.rng)

    def observation(self) -> np.ndarray:
        """The observation the next step acts on (after an episode's end: the env is
        reset now)."""
        if self.needs_reset:
            self.begin_episode()
        return self.obs

    def step(self, action: np.ndarray | None = None,
             log_prob: float = float('nan')) -> tuple[Step, EpisodeEnd | None]:
        """One env step; the episode's summary when it ended with this step. ``action``
        (with its ``log_prob``): one chosen outside, for ``observation()`` (a learner that
        acts for several seeds' collectors in one pass); None: ``act()``'s."""
        self.observation()
        if action is None:
            action, log_prob = self.act()
        next_obs, reward, terminated, truncated, info = self.env.step(action)
        # an env that sent other than it was asked (a robot's safety layer clamped the
        # action, or held it) says so: the transition stores what was sent
        action = info.get('applied_action', action)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        reward, terminated, truncated = float(reward), bool(terminated), bool(truncated)
        step = Step(self.obs, action, reward, next_obs, terminated, truncated,
                    self.episodes, self.ep_len, float(log_prob))
        self.steps += 1
        self.ep_return += reward
        self.ep_len += 1
        self.obs = next_obs
        if not (terminated or truncated):
            return step, None
        end = EpisodeEnd(self.episodes, self.ep_return, self.ep_len, terminated, self.steps)
        self.episodes += 1
        self.ep_return, self.ep_len = 0.0, 0
        self.needs_reset = True
        return step, end


class Link(Protocol):
    """How a TransitionStream's messages reach the consumers (a ROS publisher, ...)."""

    def new_message(self):
        """An empty ``rpe_interfaces/msg/Transitions`` (stamped, where stamps exist)."""

    def serialize(self, msg) -> bytes:
        """The message's CDR bytes, its checksum field last (zero)."""

    def publish(self, raw: bytes) -> None:
        """Send sealed bytes."""


class TransitionStream:
    """A sim's stream of steps to its consumers, through ``outbox`` (see the module
    docstring and ``rpe_core.transport.delivery``). ``log``: a logging.Logger-like object (an
    rclpy logger works) for the losses and resends, which must never pass unnoticed."""

    def __init__(self, outbox: Outbox, link: Link, *, env_id: str, sim_id: str,
                 run_id: str = '', epoch: int | None = None, steps_per_message: int = 1,
                 max_abs_value: float = wire.MAX_ABS_VALUE, log=None, auth=None):
        self.outbox = outbox
        self.auth = auth   # a keyed rpe_core.transport.auth.Authenticator signs each message
        self.link = link
        self.env_id, self.sim_id, self.run_id = env_id, sim_id, run_id
        # new each time the process starts: a consumer tells a restarted sim by it
        self.epoch = int(epoch) if epoch is not None else time.time_ns() & (2**63 - 1)
        self.steps_per_message = int(steps_per_message)
        self.max_abs_value = float(max_abs_value)
        self.log = log if log is not None else logging.getLogger(__name__)
        self.pending: list[Step] = []
        self._lost_reported = 0

    def add(self, step: Step, policy_version: int) -> None:
        """Queue a step; K of them, or an episode's end, make a message."""
        self.pending.append(step)
        if len(self.pending) >= self.steps_per_message or step.terminated or step.truncated:
            self.flush(policy_version)

    def flush(self, policy_version: int) -> None:
        """Send the queued steps as one message (now, unless a resend is under way: it
        goes out in its turn)."""
        if not self.pending:
            return
        obs, act, rew, nxt, term, trunc, ep, idx, logp = zip(*self.pending)
        # Sent only when every step has one (SAC, or the warm-up): entropy_rpe reads it.
        log_prob = np.asarray(logp, dtype=np.float32)
        log_prob = log_prob if np.isfinite(log_prob).all() else None
        batch = TransitionBatch(obs=np.stack(obs), action=np.stack(act),
                                reward=np.asarray(rew, dtype=np.float32),
                                next_obs=np.stack(nxt),
                                terminated=np.asarray(term, dtype=np.float32),
                                truncated=np.asarray(trunc, dtype=np.float32))
        msg = wire.fill_transitions(self.link.new_message(), batch, env_id=self.env_id,
                                    sim_id=self.sim_id, policy_version=policy_version,
                                    episode_id=ep, step_index=idx, run_id=self.run_id,
                                    sim_epoch=self.epoch, log_prob=log_prob)
        count = len(self.pending)
        self.pending.clear()
        try:   # the replay would reject it: never send what cannot be stored
            wire.read_transitions(msg, max_abs_value=self.max_abs_value)
        except ValueError as exc:
            self.outbox.declare_lost(count)
            self._lost_reported = self.outbox.lost
            self.log.error(f'{count} steps lost: the env produced an invalid transition ({exc})')
            return
        self.outbox.add(msg, count)
        if self.outbox.cursor == self.outbox.next_seq:   # else a resend sends it, in order
            self.publish(msg)

    def publish(self, msg) -> None:
        """Seal with the checksum and send (a resend is sealed anew: its
        ``declared_lost`` may have changed)."""
        msg.checksum = 0
        if self.auth is not None and self.auth.keyed:   # the MAC replaces the CRC
            self.link.publish(self.link.serialize(self.auth.sign(msg)))
            return
        self.link.publish(wire.seal_transitions(self.link.serialize(msg)))

    def resend(self, now: float) -> bool:
        """Send retained messages from the cursor while the window allows; True while a
        resend is under way (no new steps until it has caught up)."""
        outbox = self.outbox
        stalled = outbox.check_stalled(now)
        if stalled is not None:
            self.report_resend(stalled[0], stalled[1], 'stopped receiving (a gap)')
        if outbox.cursor >= outbox.next_seq:
            return False
        while outbox.cursor < outbox.next_seq and outbox.window_open():
            msg = outbox.next_resend()
            if msg is None:
                break
            self.publish(msg)
        return outbox.cursor < outbox.next_seq

    def report_resend(self, source: str, seq: int, why: str) -> None:
        lost_before, self._lost_reported = self._lost_reported, self.outbox.lost
        if self.outbox.lost > lost_before:
            self.log.error(f'{self.outbox.lost - lost_before} steps lost: {source} {why} and '
                           f'needs steps from {seq}, which are no longer retained '
                           f'(retain_limit {self.outbox.retain_limit})')
        self.log.warning(f'{source} {why}: resending from step {seq} '
                         f'(sent up to {self.outbox.next_seq})')


class StreamingCollector:
    """A Collector whose steps go out on a TransitionStream.

    - ``on_flow(msg, now)``: a consumer's flow message (``rpe_interfaces/msg/FlowControl``
      or anything with its fields): its receipts for this sim, and from the replay the
      limiter's credit. The replay's first one starts the stream: where its receipts for
      this sim end, or where this process starts when it has none (a restart or a
      resumed run neither repeats nor skips steps; see ``Collector.continue_at``).
    - ``wait_reason(subscribers)``: what stepping must wait for now ('' = nothing).
    - ``resend(now)``, ``step()``, ``flush()``: sending; ``step`` returns the episode's
      end, if the step ended one.

    ``wait_for_consumers``: step only once every required consumer has sent receipts and
    ``min_subscribers`` listen on the transitions topic.
    """

    def __init__(self, collector: Collector, stream: TransitionStream, *,
                 wait_for_consumers: bool = True, min_subscribers: int = 1):
        self.collector = collector
        self.stream = stream
        self.outbox = stream.outbox
        self.wait_for_consumers = bool(wait_for_consumers)
        self.min_subscribers = int(min_subscribers)
        self.started = False                  # the stream's start is known
        self.start_seq = collector.steps
        self.flow = None                      # the replay's latest flow message
        self.log = stream.log

    @property
    def steps(self) -> int:
        return self.collector.steps

    @property
    def episodes(self) -> int:
        return self.collector.episodes

    @property
    def warming_up(self) -> bool:
        return self.collector.warming_up

    # ----------------------------------------------------------------- receipts
    def on_flow(self, msg, now: float) -> None:
        """Take a flow message's receipts; ``wire.WireError`` (and nothing taken) for a
        malformed one: no field of it is trusted (an index past a list would crash)."""
        source = msg.source or 'replay'
        ids = list(msg.sim_ids)
        if source not in CONSUMERS or len(msg.sim_inserts) != len(ids) \
                or len(msg.sim_durable) not in (0, len(ids)):
            raise wire.WireError('malformed', f'source {source[:32]!r}, {len(ids)} sim ids, '
                                 f'{len(msg.sim_inserts)} receipts, '
                                 f'{len(msg.sim_durable)} durable counts')
        outbox, sim_id = self.outbox, self.stream.sim_id
        start = outbox.next_seq if not self.started else None
        knows_us = sim_id in ids
        if knows_us:
            i = ids.index(sim_id)
            receipt = int(msg.sim_inserts[i])
            durable = int(msg.sim_durable[i]) if msg.sim_durable else receipt
            if durable > receipt:     # a consumer keeps only what it has received
                raise wire.WireError('impossible receipts', f'{source}: {durable} steps '
                                     f'durable of {receipt} received')
        else:   # nothing from this sim yet: its stream starts where this process starts
            receipt = durable = outbox.next_seq if not self.started else self.start_seq
        if source == 'replay':
            self.flow = msg
            if not self.started:
                self._start_at(max(receipt, start))
        resend = outbox.on_receipts(source, int(msg.epoch), receipt, durable, now,
                                    knows_us=knows_us, sims=len(ids) + (not knows_us))
        if resend is not None:
            self.stream.report_resend(source, resend, 'restarted')

    def _start_at(self, start: int) -> None:
        self.outbox.start_at(start)
        self.start_seq = start
        self.started = True
        self.collector.continue_at(start)
        if start:
            self.log.info(f'continuing at step {start} (replay receipts)')

    # ----------------------------------------------------------------- pacing
    def wait_reason(self, subscribers: int) -> tuple[str, bool]:
        """(what stepping waits for, '' = nothing; whether that is routine, not worth a
        warning): every consumer must be able to take the step without loss, and the
        replay's limiter must allow more inserts."""
        outbox = self.outbox
        if self.wait_for_consumers and not outbox.ready():
            missing = outbox.missing()
            return (f'{", ".join(missing)} receipts (no flow message on '
                    f'{"/".join(missing)}/flow yet)'), False
        if self.wait_for_consumers and subscribers < self.min_subscribers:
            return (f'{self.min_subscribers} subscribers on transitions '
                    f'(have {subscribers})'), False
        if not outbox.window_open():
            return (f'receipts from {outbox.slowest()}: {outbox.in_flight_messages()} '
                    f'messages in flight, window {outbox.window()}'), False
        flow = self.flow
        if flow is None:
            return '', False
        # Other sims' transitions in flight are invisible here: assume each of the n sims
        # has as many in flight as this one, so that together they stay within the limit.
        n_sims = max(1, len(flow.sim_ids))
        in_flight = outbox.in_flight_steps('replay') + len(self.stream.pending)
        if flow.inserts + n_sims * (in_flight + 1) <= flow.allowed_inserts:
            return '', False
        return (f'replay credit: the learner has not consumed the last steps '
                f'(received {flow.inserts}, allowed {flow.allowed_inserts})'), True

    # ----------------------------------------------------------------- sending
    def resend(self, now: float) -> bool:
        return self.stream.resend(now)

    def step(self) -> EpisodeEnd | None:
        step, end = self.collector.step()
        self.stream.add(step, self.collector.policy.version)
        return end

    def flush(self) -> None:
        self.stream.flush(self.collector.policy.version)
