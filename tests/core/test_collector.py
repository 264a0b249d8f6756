"""The collector (rpe_core.transport.collector) on real envs: stepping, the warm-up, episodes, the
stream-start reseeding, and delivery of its steps through the Outbox to a consumer's
ledger as real, sealed Transitions messages (no ROS graph: the bytes are handed over)."""
from __future__ import annotations

import math

import gymnasium
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rpe_interfaces.msg import FlowControl, Transitions

from rpe_core.transport import wire
from rpe_core.transport.collector import (AgentPolicy, Collector, LatestPolicy, StreamingCollector,
                                TransitionStream)
from rpe_core.transport.delivery import Ledgers, Outbox
from rpe_core.envs import get_env_rng_state, make_env, set_env_rng_state


class NoPolicy:
    """A source with no policy yet: the collector acts at random."""

    version = 0

    def ready(self):
        return False


class Constant:
    """A source that always proposes the same action (identifiable in the steps)."""

    version = 7

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)
        self.calls = 0

    def ready(self):
        return True

    def act(self, obs, rng):
        self.calls += 1
        return self.action, float('nan')


class Bytes:
    """A Link that keeps what it would publish."""

    def __init__(self):
        self.sent: list[bytes] = []

    def new_message(self):
        return Transitions()

    def serialize(self, msg):
        return serialize_message(msg)

    def publish(self, raw):
        self.sent.append(raw)


def collect(collector, n):
    steps, ends = [], []
    for _ in range(n):
        step, end = collector.step()
        steps.append(step)
        if end is not None:
            ends.append(end)
    return steps, ends


# ------------------------------------------------------------------ stepping
def test_warm_up_is_uniform_from_the_seeded_generator_then_the_policy_acts():
    env = make_env('Pendulum-v1', seed=3)
    policy = Constant([0.25])
    collector = Collector(env, policy, seed=3, start_steps=50)
    steps, _ = collect(collector, 80)
    expected = np.random.default_rng(3)
    for s in steps[:50]:   # the same draws as the generator seeded like the collector's
        np.testing.assert_array_equal(
            s.action, expected.uniform(-1.0, 1.0, size=1).astype(np.float32))
        assert s.log_prob == pytest.approx(-math.log(2.0))   # uniform on [-1, 1]
    assert all(np.array_equal(s.action, [0.25]) and math.isnan(s.log_prob) for s in steps[50:])
    assert policy.calls == 30 and collector.steps == 80 and not collector.warming_up


def test_random_actions_go_on_until_a_policy_exists():
    collector = Collector(make_env('Pendulum-v1', seed=0), NoPolicy(), seed=0, start_steps=5)
    steps, _ = collect(collector, 20)
    assert len({float(s.action[0]) for s in steps}) == 20      # 20 distinct random draws


def test_episodes_truncated_by_the_time_limit_are_counted_apart_from_terminated_ones():
    pendulum = Collector(make_env('Pendulum-v1', seed=1), NoPolicy(), seed=1, start_steps=0)
    steps, ends = collect(pendulum, 450)
    assert [(e.episode_id, e.length, e.terminated, e.env_steps) for e in ends] == \
        [(0, 200, False, 200), (1, 200, False, 400)]
    assert steps[199].truncated and not steps[199].terminated
    assert [s.index for s in steps[:201]] == list(range(200)) + [0]
    assert [s.episode_id for s in (steps[0], steps[199], steps[200], steps[449])] == [0, 0, 1, 2]
    assert ends[0].episode_return == pytest.approx(sum(s.reward for s in steps[:200]))
    assert (pendulum.episodes, pendulum.ep_len) == (2, 50)

    # Random actions topple the inverted pendulum within a few dozen steps: terminated.
    cart = Collector(make_env('InvertedPendulum-v5', seed=1), NoPolicy(), seed=1, start_steps=0)
    steps, ends = collect(cart, 300)
    assert len(ends) >= 3 and all(e.terminated for e in ends)
    first = ends[0].length
    assert steps[first - 1].terminated and not steps[first - 1].truncated
    assert sum(e.length for e in ends) <= 300


def test_the_env_is_reset_at_the_next_step_so_a_boundary_can_be_saved_and_resumed():
    """An episode boundary holds the env's RNG state before its reset: restored into a
    fresh collector, the continuation is the very same (rpe-train's exact resume)."""
    env = make_env('InvertedPendulum-v5', seed=4)
    a = Collector(env, NoPolicy(), seed=4, start_steps=10**6)
    while True:
        last, end = a.step()
        if end is not None:
            break
    assert a.needs_reset
    saved = (get_env_rng_state(env), a.rng.bit_generator.state, a.steps, a.episodes)
    after, _ = collect(a, 40)
    assert not np.array_equal(after[0].obs, last.next_obs)    # a fresh episode's start

    b = Collector(make_env('InvertedPendulum-v5', seed=99), NoPolicy(), seed=99,
                  start_steps=10**6)
    set_env_rng_state(b.env, saved[0])
    b.rng.bit_generator.state = saved[1]
    b.steps, b.episodes = saved[2], saved[3]
    b.begin_episode()
    resumed, _ = collect(b, 40)
    for x, y in zip(after, resumed):
        np.testing.assert_array_equal(x.obs, y.obs)
        np.testing.assert_array_equal(x.action, y.action)
        assert (x.reward, x.episode_id, x.index) == (y.reward, y.episode_id, y.index)


def test_an_action_chosen_outside_steps_as_the_policy_sources_would():
    """A learner acting for several collectors at once passes each its action for
    observation() (reset first, after an episode's end)."""
    inside = Collector(make_env('InvertedPendulum-v5', seed=2), Constant([0.9]), seed=2,
                       start_steps=0)
    outside = Collector(make_env('InvertedPendulum-v5', seed=2), NoPolicy(), seed=2,
                        start_steps=0)
    for _ in range(120):
        obs = outside.observation()
        a, end_a = inside.step()
        b, end_b = outside.step(np.asarray([0.9], np.float32))
        np.testing.assert_array_equal(obs, b.obs)
        np.testing.assert_array_equal(a.obs, b.obs)
        assert (a.reward, a.terminated, end_a) == (b.reward, b.terminated, end_b)
    assert inside.episodes == outside.episodes > 0


def test_continuing_a_stream_reseeds_by_the_step():
    env = make_env('Pendulum-v1', seed=5)
    collector = Collector(env, NoPolicy(), seed=5, start_steps=10**6)
    first, _ = collect(collector, 3)
    collector.continue_at(0)                  # the stream starts here: nothing changes
    assert collector.steps == 0
    collector.continue_at(500)
    assert collector.steps == 500 and collector.ep_len == 0
    fresh = make_env('Pendulum-v1')
    obs, _ = fresh.reset(seed=5 + 500)
    np.testing.assert_array_equal(collector.obs, np.asarray(obs, dtype=np.float32))
    step, _ = collector.step()
    np.testing.assert_array_equal(
        step.action, np.random.default_rng([5, 500]).uniform(-1, 1, 1).astype(np.float32))
    assert not np.array_equal(step.action, first[0].action)


def test_latest_policy_takes_only_newer_fitting_actors_and_explores_around_them():
    import torch

    from rpe_core.agents.nets import DeterministicActor
    from rpe_core.agents.policy import actor_to_parameters

    torch.manual_seed(0)
    actor = DeterministicActor(3, 1, [16, 16])
    source = LatestPolicy('Pendulum-v1', 3, 1, exploration_noise=lambda: 0.0)
    assert not source.ready() and source.version == 0
    source.offer(actor_to_parameters(actor, 'td3', 2), env_id='Pendulum-v1', updates=20)
    assert source.ready() and (source.version, source.updates) == (2, 20)
    with pytest.raises(ValueError, match='stale version 2'):
        source.offer(actor_to_parameters(actor, 'td3', 2))
    with pytest.raises(ValueError, match='this sim runs Pendulum-v1'):
        source.offer(actor_to_parameters(actor, 'td3', 3), env_id='Hopper-v5')
    with pytest.raises(ValueError, match='env has 3/1'):
        source.offer(actor_to_parameters(DeterministicActor(4, 1, [16, 16]), 'td3', 3))
    assert source.version == 2

    obs = np.array([0.1, -0.2, 0.3], np.float32)
    rng = np.random.default_rng(0)
    greedy, log_prob = source.act(obs, rng)
    np.testing.assert_array_equal(greedy, source.actor.act(obs))   # noise std 0
    assert math.isnan(log_prob)
    source.exploration_noise = lambda: 0.5                         # a live parameter
    for seed in range(20):
        noisy, _ = source.act(obs, np.random.default_rng(seed))
        noise = np.random.default_rng(seed).normal(0.0, 0.5, size=1)
        np.testing.assert_array_equal(noisy, np.clip(greedy + noise, -1, 1).astype(np.float32))


def test_agent_policy_acts_as_rpe_train_does():
    """AgentPolicy draws exactly what rpe-train's loop draws: agent.act(obs, explore=True,
    rng), with the log-probability only where the strategy stores it."""
    from rpe_core.agents import SACAgent
    from rpe_core.config import AgentConfig
    from rpe_core.replay.strategies import make_strategy

    agent = SACAgent(3, 1, make_strategy('uniform', 1000), AgentConfig(hidden=[16, 16]), seed=0)
    obs = np.array([0.1, -0.2, 0.3], np.float32)
    a, lp = AgentPolicy(agent, with_log_prob=True).act(obs, np.random.default_rng(1))
    b, lp_b = agent.act(obs, explore=True, rng=np.random.default_rng(1), with_log_prob=True)
    np.testing.assert_array_equal(a, b)
    assert lp == float(lp_b) and np.isfinite(lp)
    c, lp_c = AgentPolicy(agent).act(obs, np.random.default_rng(1))
    np.testing.assert_array_equal(c, agent.act(obs, explore=True, rng=np.random.default_rng(1)))
    assert math.isnan(lp_c)


# ------------------------------------------------------------------ delivery
def flow(source='replay', sim_ids=(), inserts=(), durable=(), epoch=1, total=0, allowed=10**9):
    msg = FlowControl(source=source, epoch=epoch, sim_ids=list(sim_ids),
                      sim_inserts=list(inserts), sim_durable=list(durable))
    msg.inserts, msg.allowed_inserts = total, allowed
    return msg


def streaming(env_id='Pendulum-v1', k=4, start_steps=10**6, initial=0, env=None,
              max_abs_value=wire.MAX_ABS_VALUE):
    env = env if env is not None else make_env(env_id, seed=0)
    link = Bytes()
    outbox = Outbox(('replay',), max_in_flight=500, start_seq=initial)
    stream = TransitionStream(outbox, link, env_id=env_id, sim_id='/sim', run_id='r',
                              epoch=11, steps_per_message=k, max_abs_value=max_abs_value)
    col = StreamingCollector(Collector(env, NoPolicy(), seed=0, start_steps=start_steps,
                                       steps=initial), stream)
    return col, link


def deliveries(link):
    return [wire.peek_transitions_delivery(raw) for raw in link.sent]


def test_steps_go_out_k_per_message_sealed_numbered_and_closed_at_an_episode_end():
    col, link = streaming(k=64)
    col.on_flow(flow(), now=0.0)
    assert col.started and col.wait_reason(subscribers=1) == ('', False)
    for _ in range(450):
        col.step()
    col.flush()
    got = deliveries(link)
    # 200-step episodes: 64, 64, 64, 8 (the episode's end), twice, then 50 in flight
    assert [count for _, _, _, count, _, _ in got] == [64, 64, 64, 8] * 2 + [50]
    assert [seq for _, _, seq, _, _, _ in got] == \
        [0, 64, 128, 192, 200, 264, 328, 392, 400]
    assert {(run, sim, epoch, lost) for run, sim, _, _, epoch, lost in got} == \
        {('r', '/sim', 11, 0)}
    assert all(wire.transitions_checksum_ok(raw) for raw in link.sent)
    last_of_episode = deserialize_message(link.sent[3], Transitions)
    batch = wire.read_transitions(last_of_episode, obs_dim=3, act_dim=1)
    assert batch.truncated[-1] == 1 and list(last_of_episode.step_index) == list(range(192, 200))
    assert np.allclose(wire.read_log_prob(last_of_episode), -math.log(2.0))   # warm-up
    ledgers = Ledgers()
    assert sum(ledgers.admit(sim, seq, n, epoch, lost).take
               for _, sim, seq, n, epoch, lost in got) == 450


def test_an_invalid_step_is_declared_lost_and_never_sent():
    """A reward past max_abs_value would be rejected by the replay: those steps are
    declared lost on the next message, so the consumer counts them and does not wait."""
    env = gymnasium.wrappers.TransformReward(make_env('Pendulum-v1', seed=0),
                                             lambda r: 1e9 if r < -8.0 else r)
    col, link = streaming(k=1, env=env, max_abs_value=1e6)
    col.on_flow(flow(), now=0.0)
    for _ in range(400):
        col.step()
    bad = col.outbox.lost
    assert bad > 0 and len(link.sent) == 400 - bad
    ledgers, stored, lost = Ledgers(), 0, 0
    for _, sim, seq, n, epoch, declared in deliveries(link):
        admission = ledgers.admit(sim, seq, n, epoch, declared)
        assert not admission.out_of_order
        stored, lost = stored + admission.take, lost + admission.lost
    # every step is stored or counted lost, but those lost after the last sent message
    assert stored == 400 - bad and lost + (400 - ledgers['/sim'].next_seq) == bad


def test_the_stream_continues_where_the_replays_receipts_end_reseeded():
    col, link = streaming(k=1, initial=100)
    col.on_flow(flow('recorder', ['/sim'], [40]), now=0.0)   # not the replay: no start
    assert not col.started and col.steps == 100
    col.on_flow(flow(sim_ids=['/other', '/sim'], inserts=[9, 300]), now=0.0)
    assert col.started and col.steps == 300 and col.outbox.next_seq == 300
    col.step()
    assert deliveries(link)[0][2] == 300
    # a replay that knows nothing of this sim: the stream starts where this process does
    fresh, _ = streaming(k=1, initial=100)
    fresh.on_flow(flow(sim_ids=['/other'], inserts=[9]), now=0.0)
    assert fresh.steps == 100 and fresh.outbox.next_seq == 100


def test_malformed_or_impossible_flow_is_refused_and_changes_nothing():
    col, _ = streaming()
    with pytest.raises(wire.WireError, match='malformed'):
        col.on_flow(flow(sim_ids=['/sim'], inserts=[]), now=0.0)
    with pytest.raises(wire.WireError, match='malformed'):
        col.on_flow(flow(source='nobody'), now=0.0)
    with pytest.raises(wire.WireError, match='impossible receipts'):
        col.on_flow(flow(sim_ids=['/sim'], inserts=[5], durable=[6]), now=0.0)
    assert not col.started and col.flow is None and not col.outbox.consumers


def test_stepping_waits_for_receipts_subscribers_the_window_and_the_replays_credit():
    col, link = streaming(k=1)
    assert col.wait_reason(1) == ('replay receipts (no flow message on replay/flow yet)', False)
    col.on_flow(flow(total=0, allowed=3), now=0.0)
    assert col.wait_reason(0) == ('1 subscribers on transitions (have 0)', False)
    # The handshake: one message in flight until the replay's flow lists this sim.
    col.step()
    assert col.wait_reason(1)[0].startswith('receipts from replay: 1 messages in flight')
    col.on_flow(flow(sim_ids=['/sim'], inserts=[1], total=1, allowed=3), now=0.1)
    col.step()
    assert col.wait_reason(1) == ('', False)
    col.step()            # 3 received or in flight: the limiter allows no more
    what, quiet = col.wait_reason(1)
    assert quiet and what.startswith('replay credit') and 'allowed 3' in what


# ------------------------------------------------------------------ rpe-train's loop
@pytest.mark.parametrize('algo, buffer', [('td3', 'rpe'), ('sac', 'entropy_rpe')])
def test_rpe_trains_loop_through_the_collector_is_bit_identical(tmp_path, algo, buffer):
    """rpe-train's loop with its stepping taken by a Collector (AgentPolicy, the loop's
    own generator) stores the very same transitions and trains the very same agent."""
    import random

    import torch

    from rpe_core.config import AgentConfig, TrainConfig
    from rpe_core.envs import env_spec
    from rpe_core.training.factory import make_components
    from rpe_core.training.loop import Trainer
    from rpe_core.training.rng import setup_determinism

    c = TrainConfig(env='Pendulum-v1', algo=algo, buffer=buffer, steps=300, start_steps=100,
                    eval_every=150, eval_episodes=1, buffer_size=1000, checkpoint_every=0,
                    seed=3, agent=AgentConfig(batch_size=32, hidden=[32, 32]))
    trainer = Trainer(c, tmp_path / 'run', progress=False, threads=1)
    trainer.train()
    reference, reference_agent = trainer.buffer, trainer.agent
    trainer.close()

    setup_determinism(1)
    random.seed(c.seed)
    torch.manual_seed(c.seed)
    rng = np.random.default_rng(c.seed)
    env = make_env(c.env, seed=c.seed)
    spec = env_spec(env)
    strategy, buf, agent = make_components(c, spec.obs_dim, spec.act_dim)
    # RPE strategies: new rows scored on insert; entropy_rpe stores log pi(a|s)
    needs_log_prob, score_on_insert = buffer == 'entropy_rpe', strategy.score_on_insert
    collector = Collector(env, AgentPolicy(agent, with_log_prob=needs_log_prob), seed=c.seed,
                          start_steps=c.start_steps, rng=rng)
    bs = c.agent.batch_size
    while collector.steps < c.steps:
        t = collector.steps
        step, _ = collector.step()
        idx = buf.add(step.obs, step.action, step.reward, step.next_obs, step.terminated,
                      step.truncated, log_prob=step.log_prob if needs_log_prob else None)
        if score_on_insert and t >= c.start_steps:
            buf.update_priorities(idx, agent.score(buf.storage.get(idx)), buf.inserts)
        if t >= c.start_steps and buf.size >= bs:
            for _ in range(c.updates_per_step):
                res = agent.update(buf.sample(bs, rng))
                if res.priorities is not None:
                    buf.update_priorities(res.indices, res.priorities, res.generation)

    rows = np.arange(c.steps)
    ours, theirs = buf.storage.get(rows), reference.storage.get(rows)
    for name in ('obs', 'action', 'reward', 'next_obs', 'terminated', 'truncated'):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    if needs_log_prob:
        np.testing.assert_array_equal(ours.log_prob, theirs.log_prob)
    assert agent.updates == reference_agent.updates == c.steps - c.start_steps
    for a, b in zip(agent.actor.parameters(), reference_agent.actor.parameters()):
        assert torch.equal(a, b)


def test_cut_episode_ends_the_running_episode_and_resets_at_the_next_step():
    """An evaluation on the one robot cuts the training episode: its end is reported, not
    terminated, and the next step starts a new episode from a reset."""
    import gymnasium as gym

    from rpe_core.transport.collector import Collector

    class Random:
        version = 0

        def ready(self):
            return False

    col = Collector(gym.make('Pendulum-v1'), Random(), seed=0, start_steps=100)
    assert col.cut_episode() is None and col.needs_reset        # nothing to end yet
    col.observation()
    for _ in range(5):
        step, end = col.step()
        assert end is None
    end = col.cut_episode()
    assert (end.episode_id, end.length, end.terminated, end.env_steps) == (0, 5, False, 5)
    assert col.needs_reset and col.episodes == 1
    step, _ = col.step()
    assert (step.episode_id, step.index) == (1, 0)                # a new episode, from a reset
