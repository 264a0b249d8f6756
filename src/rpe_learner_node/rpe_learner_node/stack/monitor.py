"""The stack's view of its own graph, for ``train``: the statistics, evaluations and
episodes its nodes publish, turned into the run directory's eval.csv and train.csv rows,
the progress the watchdog follows, and the watchdog's diagnosis of who waits for what.

In a keyed run (``auth``) what steers the run is taken only when signed with the run's key
by the node that sends it: evaluations, replay and sim statistics, episodes and the sims'
env spec. Anything else is dropped and counted (``unauthenticated``, a throttled
WARNING); what is signed but does not make sense (an evaluation whose lists disagree, an
announcement that does not parse) is dropped and counted as ``malformed``. Neither is ever
fatal. Learner statistics and the recorder's status stay unsigned: progress hints only."""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rpe_core.envs import EVAL_SECOND_INSTANCE, SAFETY_COUNTERS
from rpe_core.training.run_dir import RunDir
from rpe_interfaces.msg import (EpisodeStats, EvaluationResult, ReplayStats, SimStats,
                                TrainingStats)
from rpe_graph import graph, params


class Monitor(Node):
    """Collects evaluations and statistics from the graph for the run directory."""

    def __init__(self, run: RunDir, sims: int, namespace: str, episodes: int = 0,
                 eval_mode: str = EVAL_SECOND_INSTANCE, spec=None, run_id: str = '',
                 auth=None, safety_before: dict | None = None):
        super().__init__('train_monitor', namespace=namespace)
        params.guard_changes(self)   # it declares nothing, but rclpy's use_sim_time
        self.run = run
        self.sims = sims
        self.eval_mode = eval_mode               # eval.csv's: where the sim evaluates
        self.episodes = episodes                 # training episodes ended, all sims
        self.episode_returns: list[float] = []   # their returns since the last train.csv row
        # train.csv's safety columns of the run's earlier sessions (None: the env has no
        # safety layer, and train.csv no such columns)
        self.safety_before = safety_before
        self.replay: ReplayStats | None = None
        self.learner: TrainingStats | None = None
        self.sim_stats: dict[str, SimStats] = {}
        # Counts of a sim's earlier processes (a restart starts its counters at 0).
        self.sim_before: dict[str, dict[str, int]] = {}
        self.heard: dict[str, float] = {}
        self.hold_beats = 0       # sim statistics sent while a robot is held (progress)
        self.evaluations: list[EvaluationResult] = []
        self.last_eval = None
        self.auth = auth if auth is not None and auth.keyed else None
        self.malformed = 0
        self._said = 0.0
        self.create_subscription(EvaluationResult, graph.EVALUATION,
                                 self._verified(self.on_eval), graph.EVALUATION_QOS)
        self.create_subscription(ReplayStats, graph.REPLAY_STATS,
                                 self._verified(self.on_replay, 'replay'), graph.STATS_QOS)
        self.create_subscription(TrainingStats, graph.LEARNER_STATS, self.on_learner,
                                 graph.STATS_QOS)
        self.create_subscription(SimStats, graph.SIM_STATS, self._verified(self.on_sim),
                                 graph.STATS_QOS)
        self.create_subscription(EpisodeStats, graph.EPISODES,
                                 self._verified(self.on_episode), graph.STATS_QOS)
        self.recorder_status = None
        self.create_subscription(DiagnosticArray, graph.RECORDER_STATUS, self.on_recorder,
                                 graph.STATS_QOS)
        # The sims' announced env spec must be the one the replay and learner were sized
        # with (``spec``): a sim of another env stops the run (``spec_problem``).
        self.spec, self.run_id, self.spec_problem = spec, run_id, ''
        if spec is not None:
            from std_msgs.msg import String
            self.create_subscription(String, graph.ENV_SPEC, self.on_spec, graph.ENV_SPEC_QOS)

    @property
    def unauthenticated(self) -> int:
        return self.auth.unauthenticated if self.auth is not None else 0

    def _dropped(self, why: str) -> None:
        now = time.monotonic()
        if now - self._said >= 10.0:     # a flood of forgeries must not flood the log
            self._said = now
            self.get_logger().warning(f'ignored: {why} ({self.unauthenticated} '
                                      f'unauthenticated, {self.malformed} malformed so far)')

    def _verified(self, callback, sender_name: str | None = None):
        """``callback`` for messages signed by their sender: the node named
        ``sender_name``, else the sim the message names (``sim_id``)."""
        def on_message(msg) -> None:
            if self.auth is not None:
                why = self.auth.check(msg, sender_name,
                                      None if sender_name else str(msg.sim_id))
                if why is not None:
                    self._dropped(f'{type(msg).__name__}: {why}')
                    return
            try:
                callback(msg)
            except (ValueError, TypeError, IndexError, KeyError) as exc:
                self.malformed += 1
                self._dropped(f'{type(msg).__name__} that makes no sense ({exc})'[:300])
        return on_message

    def on_spec(self, msg) -> None:
        from rpe_graph.env_spec import check_signed, parse_announcement
        from rpe_graph.helpers import foreign_run
        try:
            got, run_id, sim_id = parse_announcement(msg.data)
        except ValueError as exc:   # not an announcement: nobody's spec, never fatal
            self.malformed += 1
            self._dropped(f'{graph.ENV_SPEC}: {exc}'[:300])
            return
        if foreign_run(run_id, self.run_id) is not None:
            return
        why = check_signed(msg.data, self.auth)
        if why is not None:
            self._dropped(f'{graph.ENV_SPEC} of {sim_id!r}: {why}')
            return
        keys = ('obs_dim', 'act_dim', 'action_low', 'action_high')
        want, have = ({k: getattr(x, k) for k in keys} for x in (self.spec, got))
        if want != have:
            self.spec_problem = (f'{sim_id} announces env {got.env_id!r} with {have}, but the '
                                 f'replay and learner were sized for {want}')

    def on_episode(self, msg: EpisodeStats) -> None:
        self.episodes += 1
        self.episode_returns.append(float(msg.episode_return))

    def on_replay(self, msg: ReplayStats) -> None:
        self.replay = msg
        self.heard['replay'] = time.monotonic()

    def on_learner(self, msg: TrainingStats) -> None:
        self.learner = msg
        self.heard['learner'] = time.monotonic()

    def on_recorder(self, msg) -> None:
        if msg.status:
            self.recorder_status = msg.status[0]
            self.heard['recorder'] = time.monotonic()

    def on_sim(self, msg: SimStats) -> None:
        name = msg.sim_id.rsplit('/', 1)[-1]
        self.sim_stats[name] = msg
        self.heard[name] = time.monotonic()
        if msg.waiting_for.startswith(graph.SAFETY_HOLD):
            self.hold_beats += 1

    SIM_COUNTS = ('lost', 'rejected_policies', 'resent', 'unauthenticated_messages',
                  *SAFETY_COUNTERS)

    def process_started(self, name: str) -> None:
        """A new process of child ``name``: its sim counters so far are kept aside."""
        last = self.sim_stats.pop(name, None)
        if last is not None:
            before = self.sim_before.setdefault(name, {})
            for key in self.SIM_COUNTS:
                before[key] = before.get(key, 0) + int(getattr(last, key))

    def sim_counts(self, key: str) -> dict[str, int]:
        """Per sim, ``key`` (a SimStats counter) over all its processes."""
        names = set(self.sim_stats) | set(self.sim_before)
        return {n: self.sim_before.get(n, {}).get(key, 0) +
                (int(getattr(self.sim_stats[n], key)) if n in self.sim_stats else 0)
                for n in sorted(names)}

    def safety_totals(self) -> dict[str, int]:
        """train.csv's safety columns: each counter over all sims, processes and sessions
        ({} when the env has no safety layer)."""
        if self.safety_before is None:
            return {}
        return {k: int(self.safety_before.get(k, 0)) + sum(self.sim_counts(k).values())
                for k in SAFETY_COUNTERS}

    def progress(self) -> tuple:
        """(env steps, inserts, updates, safety-hold heartbeats): a robot held by its
        safety layer is a pause the operator chose, never a stall."""
        return (sum(int(m.env_steps) for m in self.sim_stats.values()), self.inserts,
                int(self.learner.updates) if self.learner else 0, self.hold_beats)

    def diagnosis(self, names) -> str:
        """Which node waits for what, from their last stats (and how stale they are)."""
        now = time.monotonic()
        latest = {'replay': self.replay, 'learner': self.learner, **self.sim_stats,
                  'recorder': self.recorder_status}
        lines = []
        for name in names:
            msg, heard = latest.get(name), self.heard.get(name)
            if msg is None or heard is None:
                lines.append(f'{name}: no statistics received (not started, or hung)')
                continue
            age = now - heard
            stale = f' [no statistics for {age:.0f} s: stopped or hung?]' if age > 5 else ''
            if name == 'recorder':     # its diagnostic status: 'recording' or its last error
                values = {kv.key: kv.value for kv in msg.values}
                lines.append(f'recorder: {msg.message}, {values.get("messages", "?")} '
                             f'messages{stale}')
                continue
            waits = msg.waiting_for or 'nothing (working)'
            lines.append(f'{name}: waits for {waits}{stale}')
        return '; '.join(lines)

    @property
    def inserts(self) -> int:
        # replay/stats, not replay/flow: flow moves with every insert and sample, and
        # following it would cost the CPU the training processes need.
        return int(self.replay.inserts) if self.replay else 0

    def on_eval(self, msg: EvaluationResult) -> None:
        # One sim evaluates; with several sims the step is the stack's total.
        step = int(msg.env_steps) if self.sims == 1 else self.inserts
        self.run.log_eval(step, msg.return_mean, msg.return_std, msg.episodes,
                          updates=int(msg.policy_updates), eval_mode=self.eval_mode,
                          return_min=min(msg.returns) if len(msg.returns) else None,
                          return_max=max(msg.returns) if len(msg.returns) else None,
                          # every episode, in evaluations.npz (as rpe-train)
                          episode_returns=list(msg.returns) if len(msg.returns) else None,
                          episode_lengths=list(msg.lengths) if len(msg.lengths) == len(
                              msg.returns) and len(msg.returns) else None)
        self.evaluations.append(msg)      # once written: one that raised is not counted
        self.last_eval = (step, float(msg.return_mean))


def log_train_row(run: RunDir, monitor: Monitor, steps: int, t0: float,
                  steps0: int = 0) -> None:
    s, r = monitor.learner, monitor.replay
    elapsed = max(time.monotonic() - t0, 1e-6)
    returns, monitor.episode_returns = monitor.episode_returns, []
    run.log_train({
        'step': steps, 'updates': s.updates, 'episodes': monitor.episodes,
        # the mean return of the training episodes that ended since the last row, as
        # rpe-train writes it
        'episode_return': sum(returns) / len(returns) if returns else None,
        'critic_loss': s.critic_loss,
        'actor_loss': s.actor_loss, 'q_loss': s.q_loss, 'q_mean': s.q_mean,
        'td_abs_mean': s.td_abs_mean, 'rpe_mean': s.rpe_mean, 'reward_loss': s.reward_loss,
        'state_loss': s.state_loss, 'alpha': s.entropy_alpha, 'xi2': s.xi2, 'xi3': s.xi3,
        'priority_mean': r.priority_mean if r else None,
        'priority_max': r.priority_max if r else None,
        'buffer_size': r.size if r else None, 'updates_per_s': s.updates_per_s,
        'steps_per_s': (steps - steps0) / elapsed,   # this session's rate
        **monitor.safety_totals()})
