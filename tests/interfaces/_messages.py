"""Test helper (not a test): one message of each rpe_interfaces type, with known content.

Shared by the publisher process (_pub_all.py) and the test, which compares what crossed
the process boundary with a freshly built copy.
"""
import numpy as np

from rpe_interfaces.msg import (EpisodeStats, EvaluationResult, FlowControl, PolicyParameters,
                                PriorityUpdate, ReplayStats, SimStats, TrainingStats,
                                Transitions)

U64_MAX = 2**64 - 1
K, OBS, ACT = 5, 11, 3


def _header(msg, frame):
    msg.header.stamp.sec = 1_700_000_000
    msg.header.stamp.nanosec = 123_456_789
    msg.header.frame_id = frame
    return msg


def transitions() -> Transitions:
    m = _header(Transitions(), 'sim_0')
    m.env_id, m.sim_id = 'Hopper-v5', 'sim_0'
    m.obs_dim, m.act_dim, m.count, m.policy_version = OBS, ACT, K, U64_MAX
    m.episode_id = np.array([3, 3, 3, 4, 4], dtype=np.uint64)
    m.step_index = np.array([997, 998, 999, 0, 1], dtype=np.uint32)
    m.obs = (np.arange(K * OBS, dtype=np.float32) * np.float32(0.1) - np.float32(2.0))
    m.action = np.linspace(-1.0, 1.0, K * ACT).astype(np.float32)
    m.reward = np.array([1.5, -0.25, 3.0e-8, 1e30, -7.0], dtype=np.float32)
    m.next_obs = (np.arange(K * OBS, dtype=np.float32) * np.float32(0.1) - np.float32(1.9))
    m.terminated = np.array([0, 0, 1, 0, 0], dtype=np.uint8)
    m.truncated = np.array([0, 0, 0, 0, 255], dtype=np.uint8)
    return m


def priority_update() -> PriorityUpdate:
    m = _header(PriorityUpdate(), 'learner')
    m.strategy, m.generation = 'rpe', 2**40 + 5
    m.indices = np.array([0, 1, 999_999, 2**62, -1, -(2**63)], dtype=np.int64)
    m.priorities = np.array([1e-6, 0.5, 1.0, 2.5, 100.0, 3.4e38], dtype=np.float32)
    return m


def policy_parameters() -> PolicyParameters:
    m = _header(PolicyParameters(), 'learner')
    m.version, m.algorithm, m.env_id, m.obs_dim, m.act_dim, m.updates = 42, 'td3', 'Hopper-v5', 11, 3, 10_000
    m.names = ['actor.l0.weight', 'actor.l0.bias', 'actor.out.weight']
    m.shape_ranks = [2, 1, 2]
    m.shape_dims = [256, 11, 256, 3, 256]
    rng = np.random.default_rng(7)
    m.data = rng.standard_normal(256 * 11 + 256 + 3 * 256).astype(np.float32)
    return m


def training_stats() -> TrainingStats:
    m = _header(TrainingStats(), 'learner')
    m.algorithm, m.strategy, m.updates, m.env_steps, m.policy_version = 'sac', 'la3p', 5000, 6000, 17
    m.critic_loss, m.actor_loss, m.q_loss, m.reward_loss, m.state_loss = 0.5, float('nan'), 0.25, 0.125, 2.0
    m.q_mean, m.rpe_mean, m.td_abs_mean, m.xi2, m.xi3 = 31.5, 0.0625, 1.75, 0.5, 0.25
    m.entropy_alpha, m.updates_per_s, m.requests_in_flight, m.failed_requests = 0.2, 123.5, 8, 3
    return m


def replay_stats() -> ReplayStats:
    m = _header(ReplayStats(), 'replay')
    m.strategy, m.size, m.capacity, m.inserts, m.sampled = 'per', 1000, 1_000_000, 1000, 256_000
    m.batches_served, m.insert_rate, m.sample_rate = 1000, 250.0, 64000.0
    m.sample_insert_ratio, m.target_ratio, m.rate_limited = 256.0, 256.0, True
    m.priority_min, m.priority_max, m.priority_mean = 1e-6, 12.5, 1.25
    m.nbytes, m.rejected_transitions, m.rejected_requests = 2**33, 1, 2
    m.stale_priority_updates, m.rejected_priority_updates = 3, 4
    m.last_rejection = 'batch_size 0: BAD_SIZE (ünïcödé ok)'
    return m


def evaluation_result() -> EvaluationResult:
    m = _header(EvaluationResult(), 'sim_eval')
    m.env_id, m.sim_id, m.env_steps, m.policy_version, m.episodes = 'Hopper-v5', 'sim_0', 50_000, 9, 10
    m.returns = np.array([3100.5, 2950.25, 3300.0, 10.0, -5.5, 0.0, 1.0, 2.0, 3.0, 4.0], dtype=np.float32)
    m.return_mean = float(np.mean(m.returns))
    m.return_std = float(np.std(m.returns))
    return m


def episode_stats() -> EpisodeStats:
    m = _header(EpisodeStats(), 'sim_0')
    m.env_id, m.sim_id, m.episode_id, m.episode_return = 'Hopper-v5', 'sim_0', 12, 1234.5
    m.length, m.env_steps, m.policy_version, m.terminated = 1000, 12_000, 11, False
    return m


def sim_stats() -> SimStats:
    m = _header(SimStats(), 'sim_0')
    m.env_id, m.sim_id, m.env_steps, m.episodes, m.policy_version = 'Hopper-v5', 'sim_0', 7777, 8, 3
    m.steps_per_s, m.warming_up, m.paused, m.rejected_policies = 850.5, True, True, 2
    m.last_rejection = 'obs_dim mismatch: 17 != 11'
    return m


def flow_control() -> FlowControl:
    m = _header(FlowControl(), 'replay')
    m.inserts, m.allowed_inserts, m.batches_served = 10_000, 10_250, 9_900
    m.sampling_allowed, m.samples_per_insert = True, 1.0
    return m


BUILDERS = {
    'Transitions': transitions, 'PriorityUpdate': priority_update,
    'PolicyParameters': policy_parameters, 'TrainingStats': training_stats,
    'ReplayStats': replay_stats, 'EvaluationResult': evaluation_result,
    'EpisodeStats': episode_stats, 'SimStats': sim_stats, 'FlowControl': flow_control,
}


def topic(name: str) -> str:
    return f'/roundtrip/{name}'
