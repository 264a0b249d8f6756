"""``ros2 run rpe_sim_node sim``: a MuJoCo (Gymnasium) simulation that feeds the replay.

- Acts randomly for the warm-up, then with a local numpy copy of the latest actor
  published on ``policy`` (validated first: newer version, shapes matching the env, all
  finite; otherwise ignored with a logged, counted reason), plus exploration noise
  (TD3: Gaussian; SAC: its own stochastic policy).
- Announces its env's spec (sizes, bounds, episode limit, id) on ``env_spec``, latched
  (``rpe_graph.env_spec``): the replay and the learner size themselves from it.
- Publishes ``transitions`` (K steps per message), ``episodes``, ``sim/stats`` and,
  every ``eval_every`` steps, ``evaluation``: the paper's protocol, deterministic
  episodes on a separately seeded env.
- Honours the replay node's back-pressure (``replay/flow``): it steps only while the
  sample-to-insert limiter allows more inserts.
- Delivers every step exactly once (``rpe_core.transport.delivery.Outbox``): each message has a
  ``seq``; at most ``max_in_flight_messages`` (shared out among the sims the consumers
  list, whose messages share one history) are unreceived by the replay (and the
  recorder, with ``require_recorder``), so the QoS history never drops one; everything
  not yet durable at those consumers is retained and resent after a gap or a consumer
  restart. A step that can never be delivered is declared lost, with an ERROR.
- Continues a stream where the replay's receipts say it stopped, so a restarted sim
  (or a resumed run) neither repeats nor skips steps.

The stepping, the warm-up, the episodes and the delivery are ``rpe_core.transport.collector``'s
(a ``StreamingCollector``); this node turns messages into its calls and back.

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
from rpe_core.transport import wire
from rpe_core.reasons import bounded
from rpe_core.transport.auth import Authenticator
from rpe_core.transport.collector import (Collector, EpisodeEnd, LatestPolicy, StreamingCollector,
                                TransitionStream)
from rpe_core.transport.delivery import Outbox
from rpe_core.envs import (EnvError, env_spec, evaluate_with_lengths,
                           make_train_and_eval_envs, safety_counters,
                           set_hold_callback, stop_holding)
from rpe_interfaces.msg import (EpisodeStats, EvaluationResult, FlowControl, PolicyParameters,
                                SimStats, Transitions)
from rpe_graph import graph, one_name, params
from rpe_graph.env_spec import announce as announce_spec
from rpe_graph.helpers import Waiting, foreign_run


class TransitionsLink:
    """The collector's messages on the ``transitions`` topic, as sealed CDR bytes."""

    def __init__(self, node: Node, publisher):
        self.clock, self.publisher = node.get_clock(), publisher

    def new_message(self) -> Transitions:
        msg = Transitions()
        msg.header.stamp = self.clock.now().to_msg()
        return msg

    def serialize(self, msg: Transitions) -> bytes:
        return serialize_message(msg)

    def publish(self, raw: bytes) -> None:
        self.publisher.publish(raw)


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        self.stop_requested = False   # request_stop: SIGINT/SIGTERM
        p = params.declare(self, params.SIM)
        one_name.refuse_taken_name(self)   # one name, one sim
        self.p = p
        self.env_id = p['env']
        self.sim_id = self.get_fully_qualified_name()
        self.seed = int(p['seed'])
        self.run_id = p['run_id']
        self.auth = Authenticator.from_key_file(p['key_file'], self.run_id, self.sim_id)
        self.waiting = Waiting(self.get_logger(), warn_after=5.0)
        self.foreign = 0
        self.corrupt = 0
        self.rejected_policies = 0
        self.last_rejection = ''
        self.last_eval_step = -1
        self.paused = False

        # One robot (a ros: env) is evaluated on itself, and the training episode that the
        # evaluation interrupted is cut there (restart_after_evaluation).
        env, self.eval_env, self.shared_eval_env = make_train_and_eval_envs(
            self.env_id, self.seed, **params.env_options(p))
        self.spec = env_spec(env)
        self.policy = LatestPolicy(self.env_id, self.spec.obs_dim, self.spec.act_dim,
                                   exploration_noise=lambda: p['exploration_noise'])
        # Latched: a replay or learner that cannot make this env sizes itself from it.
        self.spec_pub = announce_spec(self, self.spec, self.env_id, self.run_id, self.auth)
        self.transitions_pub = self.create_publisher(Transitions, graph.TRANSITIONS,
                                                     graph.TRANSITIONS_QOS)
        outbox = Outbox(('replay', 'recorder') if p['require_recorder'] else ('replay',),
                        max_in_flight=p['max_in_flight_messages'],
                        retain_limit=p['retain_limit'], resend_after=p['resend_after'],
                        start_seq=int(p['initial_steps']))
        self.outbox = outbox
        self.collector = StreamingCollector(
            Collector(env, self.policy, seed=self.seed, start_steps=p['start_steps'],
                      steps=int(p['initial_steps'])),
            TransitionStream(outbox, TransitionsLink(self, self.transitions_pub),
                             env_id=self.env_id, sim_id=self.sim_id, run_id=self.run_id,
                             steps_per_message=p['transitions_per_message'],
                             max_abs_value=p['max_abs_value'], log=self.get_logger(),
                             auth=self.auth),
            wait_for_consumers=p['wait_for_replay'], min_subscribers=p['min_subscribers'])
        self._rate_mark = (time.monotonic(), 0)
        # A step held by the safety layer (enable off, e-stop on) keeps the statistics
        # coming, marked as a hold: the run pauses, and the supervisor sees a live node.
        self.holding, self._hold_seen = '', 0.0
        # the training env and the eval env, once each (one robot is both)
        self.envs = list({id(x): x for x in (env, self.eval_env)}.values())
        for e in self.envs:
            set_hold_callback(e, self.on_hold)

        self.episode_pub = self.create_publisher(EpisodeStats, graph.EPISODES, graph.STATS_QOS)
        self.eval_pub = self.create_publisher(EvaluationResult, graph.EVALUATION,
                                              graph.EVALUATION_QOS)
        self.stats_pub = self.create_publisher(SimStats, graph.SIM_STATS, graph.STATS_QOS)
        # Sealed (CRC-32), and in a keyed run signed: a corrupted or forged policy or flow
        # copy is counted, never acted on; a policy counts only from the run's learner.
        graph.create_sealed_subscription(self, PolicyParameters, graph.POLICY, self.on_policy,
                                         graph.LATCHED_QOS, self._corrupt('policy'),
                                         auth=self.auth, sender_name='learner')
        for topic, source in ((graph.FLOW, 'replay'), (graph.RECORDER_FLOW, 'recorder')):
            graph.create_sealed_subscription(self, FlowControl, topic, self.on_flow,
                                             graph.LATCHED_QOS, self._corrupt(topic),
                                             auth=self.auth, sender_name=source)
        self.create_timer(p['stats_period'], self.publish_stats)
        self.get_logger().info(
            f'{self.env_id}: obs_dim={self.spec.obs_dim} act_dim={self.spec.act_dim} '
            f'seed={self.seed} warm-up={p["start_steps"]} K={p["transitions_per_message"]}')

    @property
    def steps(self) -> int:
        return self.collector.steps

    # ------------------------------------------------------------------ inputs
    def _corrupt(self, what: str):
        def on_corrupt(reason: str, detail: str) -> None:
            self.rejected_policies += what == 'policy'
            self.corrupt += 1
            self.last_rejection = bounded(f'{what}: {reason}: {detail}')
            self.get_logger().warning(f'{what} ignored: {reason}: {detail}',
                                      throttle_duration_sec=5.0)
        return on_corrupt

    def _foreign(self, run_id: str, what: str) -> bool:
        why = foreign_run(run_id, self.run_id)
        if why is None:
            return False
        self.foreign += 1
        self.get_logger().warning(f'{what} of another run ignored ({why})',
                                  throttle_duration_sec=5.0)
        return True

    def on_policy(self, msg: PolicyParameters) -> None:
        if self._foreign(msg.run_id, 'policy'):
            self.rejected_policies += 1
            return
        try:
            self.policy.offer(wire.read_policy(msg), env_id=msg.env_id,
                              updates=int(msg.updates))
        except ValueError as exc:
            self.rejected_policies += 1
            self.last_rejection = bounded(exc)
            self.get_logger().warning(f'policy ignored: {exc}', throttle_duration_sec=2.0)

    def on_flow(self, msg: FlowControl) -> None:
        if self._foreign(msg.run_id, 'flow'):
            return
        try:
            self.collector.on_flow(msg, time.monotonic())
        except wire.WireError as exc:
            self._corrupt('flow')(exc.reason, exc.detail)

    # ------------------------------------------------------------------ outputs
    def publish_episode(self, end: EpisodeEnd) -> None:
        msg = EpisodeStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.episode_id = end.episode_id
        msg.episode_return = end.episode_return
        msg.length = end.length
        msg.env_steps = end.env_steps
        msg.policy_version = self.policy.version
        msg.terminated = end.terminated
        graph.publish_sealed(self.episode_pub, msg, self.auth)

    def evaluate(self, executor) -> None:
        """The paper's protocol on the separate eval env; publishes EvaluationResult."""
        deadline = time.monotonic() + self.p['policy_wait_timeout']
        while not self.policy.ready() and time.monotonic() < deadline and self.running():
            executor.spin_once(timeout_sec=0.05)
        if not self.policy.ready():
            self.get_logger().warning(f'no policy received: evaluation at step {self.steps} '
                                      'skipped')
            return
        actor = self.policy.actor
        holds = safety_counters(self.eval_env)['safety_holds']
        returns, lengths = evaluate_with_lengths(actor.act, self.env_id, self.seed,
                                                 self.p['eval_episodes'], env=self.eval_env)
        if self.stop_requested and safety_counters(self.eval_env)['safety_holds'] > holds:
            # a stop ended a hold (request_stop): the episodes after it did not wait
            self.get_logger().warning(f'evaluation at step {self.steps} not published: '
                                      'the stop came while the robot was held')
            return
        mean, std = float(np.mean(returns)), float(np.std(returns))
        msg = EvaluationResult()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.env_steps = self.steps
        msg.policy_version = actor.version
        msg.policy_updates = self.policy.updates
        msg.episodes = len(returns)
        msg.return_mean, msg.return_std = mean, std
        msg.returns = [float(r) for r in returns]
        msg.lengths = [int(n) for n in lengths]
        graph.publish_sealed(self.eval_pub, msg, self.auth)
        self.last_eval_step = self.steps
        self.get_logger().info(f'evaluation at step {self.steps}: {mean:.1f} ± {std:.1f} '
                               f'(policy v{actor.version})')
        self.restart_after_evaluation()

    def restart_after_evaluation(self) -> None:
        """A shared eval env (one robot) moved: the training episode it was in ends where it
        was (its steps are sent as they were; none spans the evaluation), and the next step
        starts a new one from a reset."""
        if not self.shared_eval_env:
            return
        self.collector.flush()
        end = self.collector.collector.cut_episode()
        if end is not None:
            self.publish_episode(end)

    def on_hold(self, why: str) -> None:
        self.holding, self._hold_seen = why, time.monotonic()
        self.publish_stats()

    def publish_stats(self) -> None:
        now = time.monotonic()
        holding = self.holding if now - self._hold_seen < 2.5 else ''
        t0, s0 = self._rate_mark
        self._rate_mark = (now, self.steps)
        msg = SimStats()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.env_id, msg.sim_id = self.env_id, self.sim_id
        msg.env_steps = self.steps
        msg.episodes = self.collector.episodes
        msg.policy_version = self.policy.version
        msg.steps_per_s = (self.steps - s0) / max(now - t0, 1e-6)
        msg.warming_up = self.collector.warming_up
        msg.paused = self.paused or bool(holding)
        msg.rejected_policies = self.rejected_policies
        msg.last_rejection = self.last_rejection
        msg.waiting_for = graph.SAFETY_HOLD + holding if holding else self.waiting.what
        msg.in_flight = self.outbox.in_flight_steps('replay')
        msg.retained = self.outbox.retained_steps
        msg.resent = self.outbox.resent
        msg.lost = self.outbox.lost
        msg.unauthenticated_messages = self.auth.unauthenticated
        for key, value in safety_counters(self.collector.collector.env).items():
            setattr(msg, key, value)
        graph.publish_sealed(self.stats_pub, msg, self.auth)

    # ------------------------------------------------------------------ main loop
    def request_stop(self) -> None:
        """SIGINT/SIGTERM (graph.run_node, graceful): stop stepping, deliver what is in
        flight, then exit. A robot held by its safety layer (enable, e-stop) stops waiting:
        the step returns, and the graceful stop does not wait for the hold to end."""
        self.stop_requested = True
        for env in self.envs:
            stop_holding(env)

    def running(self) -> bool:
        return rclpy.ok() and not self.stop_requested

    def deliver_in_flight(self, executor, timeout: float = 10.0) -> None:
        """Before exiting, wait (at most ``timeout`` s) until every consumer has received
        every step sent: a step published just before the process ends can reach one
        consumer and not the other (its writer is gone before a retransmission), and the
        replay and the bag would then hold different steps."""
        outbox, end = self.outbox, time.monotonic() + timeout
        while rclpy.ok() and outbox.floor('receipt') < outbox.next_seq and \
                time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
            self.collector.resend(time.monotonic())
        left = outbox.next_seq - outbox.floor('receipt')
        if left > 0:
            self.get_logger().error(f'stopping with {left} steps not received by every '
                                    f'consumer after {timeout:g} s')

    def run(self, executor) -> None:
        try:
            self._run(executor)
        except EnvError as exc:   # e.g. a robot's topic went stale: one line, exit 1
            self.get_logger().error(f'{self.env_id}: stopped: {exc}')
            raise SystemExit(1) from None

    def _run(self, executor) -> None:
        max_steps, eval_every = int(self.p['steps']), int(self.p['eval_every'])
        collector = self.collector
        while self.running():
            if max_steps and self.steps >= max_steps:
                break
            executor.spin_once(timeout_sec=0)
            if collector.resend(time.monotonic()):   # the window is full: wait for receipts
                executor.spin_once(timeout_sec=0.05)
                continue
            what, quiet = collector.wait_reason(self.transitions_pub.get_subscription_count())
            if not self.waiting.update(what, quiet):
                collector.flush()  # never hold back steps the limiter is waiting for
                self.paused = True
                # Returns as soon as the replay's next flow message arrives: no polling.
                executor.spin_once(timeout_sec=0.05)
                continue
            self.paused = False
            if eval_every and self.steps == 0 and self.last_eval_step < 0:
                self.evaluate(executor)   # the untrained policy, as rpe-train: curves start at 0
            end = collector.step()
            if end is not None:
                self.publish_episode(end)
            if eval_every and self.steps % eval_every == 0:
                collector.flush()
                self.evaluate(executor)
        collector.flush()
        if max_steps and self.steps >= max_steps and self.last_eval_step != self.steps \
                and eval_every:
            self.evaluate(executor)
        self.get_logger().info(f'done: {self.steps} steps, '
                               f'{collector.episodes} episodes')
        self.publish_stats()
        # Stay on the graph (latched evaluations stay available, and a consumer that
        # restarts still gets what it lacks) until shut down.
        while self.running():
            executor.spin_once(timeout_sec=0.1)
            collector.resend(time.monotonic())
        self.deliver_in_flight(executor)


def main(args=None) -> int:
    return graph.run_node('sim', SimNode, run=SimNode.run, args=args, graceful=True)


if __name__ == '__main__':
    sys.exit(main())
