"""``ros2 run rpe_sim_node sim``: a MuJoCo (Gymnasium) simulation that feeds the replay.

- Acts randomly for the warm-up, then with a local numpy copy of the latest actor
  published on ``policy`` (validated first: newer version, shapes matching the env, all
  finite; otherwise ignored with a logged, counted reason), plus exploration noise
  (TD3: Gaussian; SAC: its own stochastic policy).
- Publishes ``transitions`` (K steps per message), ``episodes``, ``sim/stats`` and,
  every ``eval_every`` steps, ``evaluation``: the paper's protocol, deterministic
  episodes on a separately seeded env.
- Honours the replay node's back-pressure (``replay/flow``): it steps only while the
  sample-to-insert limiter allows more inserts.
- Delivers every step exactly once (``rpe_core.delivery.Outbox``): each message has a
  ``seq``; at most ``max_in_flight_messages`` (shared out among the sims the consumers
  list, whose messages share one history) are unreceived by the replay (and the
  recorder, with ``require_recorder``), so the QoS history never drops one; everything
  not yet durable at those consumers is retained and resent after a gap or a consumer
  restart. A step that can never be delivered is declared lost, with an ERROR.
- Continues a stream where the replay's receipts say it stopped, so a restarted sim
  (or a resumed run) neither repeats nor skips steps.

Several sims can feed one replay node: give each its own node name and seed
(``--ros-args -r __node:=sim_1 -p seed:=1``). Parameters: ``rpe_graph.params.SIM``.
"""
from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rpe_core import wire
from rpe_core.delivery import Outbox
from rpe_core.envs import EVAL_SEED_OFFSET, env_spec, evaluate_with_lengths, make_env
from rpe_core.policy import NumpyPolicy
from rpe_core.replay.api import TransitionBatch
from rpe_interfaces.msg import (EpisodeStats, EvaluationResult, FlowControl, PolicyParameters,
                                SimStats, Transitions)
from rpe_graph import graph, one_name, params


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        p = params.declare(self, params.SIM)
        one_name.refuse_taken_name(self)   # one name, one sim
        self.p = p
        self.env_id = p['env']
        self.sim_id = self.get_fully_qualified_name()
        self.seed = int(p['seed'])
        self.k = int(p['transitions_per_message'])
        self.run_id = p['run_id']
        self.epoch = time.time_ns() & (2**63 - 1)
        self.outbox = Outbox(('replay', 'recorder') if p['require_recorder'] else ('replay',),
                             max_in_flight=p['max_in_flight_messages'],
                             retain_limit=p['retain_limit'], resend_after=p['resend_after'],
                             start_seq=int(p['initial_steps']))
        self.started = False      # the stream's start is known (first replay receipts)
        self.waiting_for = ''
        self._waiting_since = None
        self.foreign = 0
        self.corrupt = 0

        self.env = make_env(self.env_id, seed=self.seed)
        self.spec = env_spec(self.env)
        self.eval_env = make_env(self.env_id, seed=self.seed + EVAL_SEED_OFFSET)
        self.rng = np.random.default_rng(self.seed)
        obs, _ = self.env.reset(seed=self.seed)
        self.obs = np.asarray(obs, dtype=np.float32)

        self.policy: NumpyPolicy | None = None
        self.policy_updates = 0
        self.rejected_policies = 0
        self.last_rejection = ''
        self.flow: FlowControl | None = None
        self._start_seq = int(p['initial_steps'])
        self._lost_reported = 0
        self.steps = int(p['initial_steps'])
        self.episodes = 0
        self.ep_return, self.ep_len = 0.0, 0
        self.last_eval_step = -1
        self.paused = False
        self._pending: list[tuple] = []
        self._rate_mark = (time.monotonic(), 0)

        self.transitions_pub = self.create_publisher(Transitions, graph.TRANSITIONS,
                                                     graph.TRANSITIONS_QOS)
        self.episode_pub = self.create_publisher(EpisodeStats, graph.EPISODES, graph.STATS_QOS)
        self.eval_pub = self.create_publisher(EvaluationResult, graph.EVALUATION,
                                              graph.EVALUATION_QOS)
        self.stats_pub = self.create_publisher(SimStats, graph.SIM_STATS, graph.STATS_QOS)
        # Sealed (CRC-32): a corrupted policy or flow copy is counted, never acted on.
        graph.create_sealed_subscription(self, PolicyParameters, graph.POLICY, self.on_policy,
                                         graph.LATCHED_QOS, self._corrupt('policy'))
        for topic in (graph.FLOW, graph.RECORDER_FLOW):
            graph.create_sealed_subscription(self, FlowControl, topic, self.on_flow,
                                             graph.LATCHED_QOS, self._corrupt(topic))
        self.create_timer(p['stats_period'], self.publish_stats)
        self.get_logger().info(
            f'{self.env_id}: obs_dim={self.spec.obs_dim} act_dim={self.spec.act_dim} '
            f'seed={self.seed} warm-up={p["start_steps"]} K={self.k}')

    # ------------------------------------------------------------------ inputs
    def _corrupt(self, what: str):
        def on_corrupt(reason: str, detail: str) -> None:
            self.rejected_policies += what == 'policy'
            self.corrupt += 1
            self.last_rejection = f'{what}: {reason}: {detail}'
            self.get_logger().warning(f'{what} ignored: {reason}: {detail}',
                                      throttle_duration_sec=5.0)
        return on_corrupt

    def _foreign(self, run_id: str, what: str) -> bool:
        if not self.run_id or run_id == self.run_id:
            return False
        self.foreign += 1
        self.get_logger().warning(f'{what} of another run ignored (run_id {run_id[:64]!r}, '
                                  f'this run is {self.run_id!r})', throttle_duration_sec=5.0)
        return True

    def on_policy(self, msg: PolicyParameters) -> None:
        if self._foreign(msg.run_id, 'policy'):
            self.rejected_policies += 1
            return
        try:
            params = wire.read_policy(msg)
            if self.policy is not None and params.version <= self.policy.version:
                raise ValueError(f'stale version {params.version} '
                                 f'(have {self.policy.version})')
            if (params.obs_dim, params.act_dim) != (self.spec.obs_dim, self.spec.act_dim):
                raise ValueError(f'policy for obs_dim={params.obs_dim} act_dim='
                                 f'{params.act_dim}, env has {self.spec.obs_dim}/'
                                 f'{self.spec.act_dim}')
            if msg.env_id and msg.env_id != self.env_id:
                raise ValueError(f'policy for {msg.env_id}, this sim runs {self.env_id}')
            self.policy = NumpyPolicy.from_parameters(params)  # validates shapes, finiteness
            self.policy_updates = int(msg.updates)
        except ValueError as exc:
            self.rejected_policies += 1
            self.last_rejection = str(exc)
            self.get_logger().warning(f'policy ignored: {exc}', throttle_duration_sec=2.0)

    def on_flow(self, msg: FlowControl) -> None:
        if self._foreign(msg.run_id, 'flow'):
            return
        source = msg.source or 'replay'
        ids = list(msg.sim_ids)
        if source not in ('replay', 'recorder') or len(msg.sim_inserts) != len(ids) \
                or len(msg.sim_durable) not in (0, len(ids)):
            # trust no field of a malformed message (an index past a list would crash)
            self._corrupt('flow')('malformed', f'source {source[:32]!r}, {len(ids)} sim ids, '
                                  f'{len(msg.sim_inserts)} receipts, '
                                  f'{len(msg.sim_durable)} durable counts')
            return
        start = self.outbox.next_seq if not self.started else None
        if self.sim_id in ids:
            i = ids.index(self.sim_id)
            receipt = int(msg.sim_inserts[i])
            durable = int(msg.sim_durable[i]) if msg.sim_durable else receipt
            if durable > receipt:     # a consumer keeps only what it has received
                self._corrupt('flow')('impossible receipts', f'{source}: {durable} steps '
                                      f'durable of {receipt} received')
                return
        else:   # nothing from this sim yet: its stream starts where this process starts
            receipt = durable = self.outbox.next_seq if not self.started else self._start_seq
        if source == 'replay':
            self.flow = msg
            if not self.started:
                # Continue the stream where the replay's receipts end (a restart or resume).
                start = max(receipt, start)
                self.outbox.next_seq = self.outbox.cursor = start
                self._start_seq = start
                self.steps = start
                self.started = True
                if start:
                    # A new stream of experience from here: reseeded by the step, so a
                    # restarted or resumed sim does not replay the steps it began with.
                    self.rng = np.random.default_rng([self.seed, start])
                    obs, _ = self.env.reset(seed=self.seed + start)
                    self.obs = np.asarray(obs, dtype=np.float32)
                    self.ep_return, self.ep_len = 0.0, 0
                    self.get_logger().info(f'continuing at step {start} (replay receipts)')
        resend = self.outbox.on_receipts(source, int(msg.epoch), receipt, durable,
                                         time.monotonic(), knows_us=self.sim_id in ids,
                                         sims=len(ids) + (self.sim_id not in ids))
        if resend is not None:
            self._report_resend(source, resend, 'restarted')

    def _report_resend(self, source: str, seq: int, why: str) -> None:
        lost_before = self._lost_reported
        self._lost_reported = self.outbox.lost
        if self.outbox.lost > lost_before:
            self.get_logger().error(
                f'{self.outbox.lost - lost_before} steps lost: {source} {why} and needs '
                f'steps from {seq}, which are no longer retained (retain_limit '
                f'{self.p["retain_limit"]})')
        self.get_logger().warning(f'{source} {why}: resending from step {seq} '
                                  f'(sent up to {self.outbox.next_seq})')

    def may_step(self) -> bool:
        """Back-pressure: step only while every consumer can take it without loss and the
        replay's limiter allows more inserts."""
        subs = self.transitions_pub.get_subscription_count()
        if self.p['wait_for_replay'] and not self.outbox.ready():
            return self._wait(f'{", ".join(self.outbox.missing())} receipts (no flow message '
                              f'on {"/".join(self.outbox.missing())}/flow yet)')
        if self.p['wait_for_replay'] and subs < self.p['min_subscribers']:
            return self._wait(f'{self.p["min_subscribers"]} subscribers on transitions '
                              f'(have {subs})')
        if not self.outbox.window_open():
            slow = min(self.outbox.required,
                       key=lambda c: self.outbox.consumers[c].receipt
                       if c in self.outbox.consumers else -1)
            return self._wait(f'receipts from {slow}: {self.outbox.in_flight_messages()} '
                              f'messages in flight, window {self.outbox.window()}')
        if self.flow is None:
            return self._wait('')
        # Other sims' transitions in flight are invisible here: assume each of the n sims
        # has as many in flight as this one, so that together they stay within the limit.
        n_sims = max(1, len(self.flow.sim_ids))
        in_flight = self.outbox.in_flight_steps('replay') + len(self._pending)
        if self.flow.inserts + n_sims * (in_flight + 1) <= self.flow.allowed_inserts:
            return self._wait('')
        return self._wait(f'replay credit: the learner has not consumed the last steps '
                          f'(received {self.flow.inserts}, allowed {self.flow.allowed_inserts})',
                          quiet=True)

    def _wait(self, what: str, quiet: bool = False) -> bool:
        """Record what this sim waits for ('' = nothing); say so when it lasts."""
        now = time.monotonic()
        if not what:
            self.waiting_for, self._waiting_since = '', None
            return True
        if what.split(':')[0] != self.waiting_for.split(':')[0] or self._waiting_since is None:
            self._waiting_since = now
        self.waiting_for = what
        if not quiet and now - self._waiting_since > 5.0:
            self.get_logger().warning(f'waiting for {what} ({now - self._waiting_since:.0f} s)',
                                      throttle_duration_sec=10.0)
        return False

    # ------------------------------------------------------------------ acting
    def act(self) -> tuple[np.ndarray, float]:
        """The action and its log-probability under the acting policy (uniform in the
        warm-up: -|A| log 2; TD3's noisy action has none: NaN)."""
        act_dim = self.spec.act_dim
        if self.steps < self.p['start_steps'] or self.policy is None:
            return (self.rng.uniform(-1.0, 1.0, size=act_dim).astype(np.float32),
                    -act_dim * float(np.log(2.0)))
        if self.policy.algorithm == 'sac':
            action, log_prob = self.policy.act(self.obs, deterministic=False, rng=self.rng,
                                               with_log_prob=True)
            return action, float(log_prob)
        action = self.policy.act(self.obs)
        noise = self.rng.normal(0.0, self.p['exploration_noise'], size=act_dim)
        return np.clip(action + noise, -1.0, 1.0).astype(np.float32), float('nan')

    def step(self) -> None:
        action, log_prob = self.act()
        next_obs, reward, terminated, truncated, _ = self.env.step(action)
        next_obs = np.asarray(next_obs, dtype=np.float32)
        self._pending.append((self.obs, action, float(reward), next_obs, bool(terminated),
                              bool(truncated), self.episodes, self.ep_len, log_prob))
        self.steps += 1
        self.ep_return += float(reward)
        self.ep_len += 1
        self.obs = next_obs
        done = terminated or truncated
        if len(self._pending) >= self.k or done:
            self.flush()
        if done:
            self.publish_episode(bool(terminated))
            obs, _ = self.env.reset()
            self.obs = np.asarray(obs, dtype=np.float32)

    def flush(self) -> None:
        if not self._pending:
            return
        obs, act, rew, nxt, term, trunc, ep, idx, logp = zip(*self._pending)
        # Sent only when every step has one (SAC, or the warm-up): entropy_rpe reads it.
        log_prob = np.asarray(logp, dtype=np.float32)
        log_prob = log_prob if np.isfinite(log_prob).all() else None
        batch = TransitionBatch(obs=np.stack(obs), action=np.stack(act),
                                reward=np.asarray(rew, dtype=np.float32),
                                next_obs=np.stack(nxt),
                                terminated=np.asarray(term, dtype=np.float32),
                                truncated=np.asarray(trunc, dtype=np.float32))
        msg = Transitions()
        msg.header.stamp = self.get_clock().now().to_msg()
        wire.fill_transitions(msg, batch, env_id=self.env_id, sim_id=self.sim_id,
                              policy_version=self.policy.version if self.policy else 0,
                              episode_id=ep, step_index=idx, run_id=self.run_id,
                              sim_epoch=self.epoch, log_prob=log_prob)
        count = len(self._pending)
        self._pending.clear()
        try:   # the replay would reject it: never send what cannot be stored
            wire.read_transitions(msg, max_abs_value=self.p['max_abs_value'])
        except ValueError as exc:
            self.outbox.pending_lost += count
            self.outbox.next_seq += count
            self.outbox.cursor = self.outbox.next_seq
            self.outbox.lost += count
            self._lost_reported = self.outbox.lost
            self.get_logger().error(f'{count} steps lost: the env produced an invalid '
                                    f'transition ({exc})')
            return
        self.outbox.add(msg, count)
        if self.outbox.cursor == self.outbox.next_seq:   # else a resend sends it, in order
            self._publish(msg)

    # ------------------------------------------------------------------ outputs
    def publish_episode(self, terminated: bool) -> None:
        msg = EpisodeStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.episode_id = self.episodes
        msg.episode_return = self.ep_return
        msg.length = self.ep_len
        msg.env_steps = self.steps
        msg.policy_version = self.policy.version if self.policy else 0
        msg.terminated = terminated
        self.episode_pub.publish(msg)
        self.episodes += 1
        self.ep_return, self.ep_len = 0.0, 0

    def evaluate(self, executor) -> None:
        """The paper's protocol on the separate eval env; publishes EvaluationResult."""
        deadline = time.monotonic() + self.p['policy_wait_timeout']
        while self.policy is None and time.monotonic() < deadline and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        if self.policy is None:
            self.get_logger().warning(f'no policy received: evaluation at step {self.steps} '
                                      'skipped')
            return
        policy = self.policy
        returns, lengths = evaluate_with_lengths(policy.act, self.env_id, self.seed,
                                                 self.p['eval_episodes'], env=self.eval_env)
        mean, std = float(np.mean(returns)), float(np.std(returns))
        msg = EvaluationResult()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.env_steps = self.steps
        msg.policy_version = policy.version
        msg.policy_updates = self.policy_updates
        msg.episodes = len(returns)
        msg.return_mean, msg.return_std = mean, std
        msg.returns = [float(r) for r in returns]
        msg.lengths = [int(n) for n in lengths]
        self.eval_pub.publish(msg)
        self.last_eval_step = self.steps
        self.get_logger().info(f'evaluation at step {self.steps}: {mean:.1f} ± {std:.1f} '
                               f'(policy v{policy.version})')

    def publish_stats(self) -> None:
        now = time.monotonic()
        t0, s0 = self._rate_mark
        self._rate_mark = (now, self.steps)
        msg = SimStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.env_steps = self.steps
        msg.episodes = self.episodes
        msg.policy_version = self.policy.version if self.policy else 0
        msg.steps_per_s = (self.steps - s0) / max(now - t0, 1e-6)
        msg.warming_up = self.steps < self.p['start_steps']
        msg.paused = self.paused
        msg.rejected_policies = self.rejected_policies
        msg.last_rejection = self.last_rejection
        msg.waiting_for = self.waiting_for
        msg.in_flight = self.outbox.in_flight_steps('replay')
        msg.retained = self.outbox.retained_steps
        msg.resent = self.outbox.resent
        msg.lost = self.outbox.lost
        self.stats_pub.publish(msg)

    def _publish(self, msg: Transitions) -> None:
        """Serialize, seal with the checksum, publish the bytes (a resend is sealed anew:
        its ``declared_lost`` may have changed)."""
        msg.checksum = 0
        self.transitions_pub.publish(wire.seal_transitions(serialize_message(msg)))

    def _resend(self) -> bool:
        """Send retained messages from the cursor while the window allows; True while a
        resend is under way (no new steps until it has caught up)."""
        outbox = self.outbox
        stalled = outbox.check_stalled(time.monotonic())
        if stalled is not None:
            self._report_resend(stalled[0], stalled[1], 'stopped receiving (a gap)')
        if outbox.cursor >= outbox.next_seq:
            return False
        while outbox.cursor < outbox.next_seq and outbox.window_open():
            msg = outbox.next_resend()
            if msg is None:
                break
            self._publish(msg)
        return outbox.cursor < outbox.next_seq

    # ------------------------------------------------------------------ main loop
    def run(self, executor) -> None:
        max_steps, eval_every = int(self.p['steps']), int(self.p['eval_every'])
        while rclpy.ok():
            if max_steps and self.steps >= max_steps:
                break
            executor.spin_once(timeout_sec=0)
            if self._resend():   # the window is full: wait for receipts
                executor.spin_once(timeout_sec=0.05)
                continue
            if not self.may_step():
                self.flush()  # never hold back steps the limiter is waiting for
                self.paused = True
                # Returns as soon as the replay's next flow message arrives: no polling.
                executor.spin_once(timeout_sec=0.05)
                continue
            self.paused = False
            if eval_every and self.steps == 0 and self.last_eval_step < 0:
                self.evaluate(executor)   # the untrained policy, as rpe-train: curves start at 0
            self.step()
            if eval_every and self.steps % eval_every == 0:
                self.flush()
                self.evaluate(executor)
        self.flush()
        if max_steps and self.steps >= max_steps and self.last_eval_step != self.steps \
                and eval_every:
            self.evaluate(executor)
        self.get_logger().info(f'done: {self.steps} steps, {self.episodes} episodes')
        self.publish_stats()
        # Stay on the graph (latched evaluations stay available, and a consumer that
        # restarts still gets what it lacks) until shut down.
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            self._resend()


def main(args=None) -> int:
    return graph.run_node('sim', SimNode, run=SimNode.run, args=args)


if __name__ == '__main__':
    sys.exit(main())
