"""``policy_runner``: drive a robot with a trained policy, over the robot's own topics.

    ros2 run rpe_learner_node policy_runner --robot robot.yaml --actor actor.pt
    ros2 run rpe_learner_node policy_runner --robot robot.yaml --follow-policy \\
        --namespace /rpe/<run>

The robot YAML is the one training used (``--env ros:robot.yaml``, see
``rpe_sim_node.topic_env``): the same topics, bounds, mode and control period. The policy
is a TorchScript actor written by ``rpe-eval RUN --export actor.pt`` (observation in,
action in the robot's units out; it needs only torch), or, with ``--follow-policy``, the
newest policy a running learner publishes on its ``policy`` topic.

Each episode starts with the robot's reset and ends at termination or
``max_episode_steps``; one JSON line per episode (``return``, ``length``) and, after
``--episodes`` episodes, a summary line (``return_mean``). ``--episodes 0`` drives until
Ctrl-C. When a topic goes stale the runner publishes the safe action (``--safe-action``,
zeros by default), says so on stderr and waits for the robot; if it has not answered
within ``--stale-exit`` seconds it stops with exit 1.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


class TorchScriptPolicy:
    """A ``rpe-eval --export`` actor: observation -> action in the robot's units."""

    def __init__(self, path: str):
        import torch
        self.torch = torch
        extra = {'meta.json': ''}
        self.module = torch.jit.load(path, map_location='cpu', _extra_files=extra)
        self.meta = json.loads(extra['meta.json'] or '{}')

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with self.torch.inference_mode():
            return self.module(self.torch.as_tensor(obs, dtype=self.torch.float32)).numpy()


class LivePolicy:
    """The newest policy on a learner's ``policy`` topic (rpe_core's numpy actor, in the
    robot's units); None until the first one arrived."""

    def __init__(self, robot, namespace: str, low, high):
        from rpe_core.envs import action_to_env
        from rpe_core.agents.policy import NumpyPolicy
        from rpe_core.transport import wire
        from rpe_graph import graph
        from rpe_interfaces.msg import PolicyParameters

        self.policy, self.low, self.high = None, low, high
        self._to_env = action_to_env
        topic = f'{namespace.rstrip("/")}/{graph.POLICY}' if namespace else graph.POLICY

        def on_policy(msg):
            try:
                params = wire.read_policy(msg)
                if self.policy is None or params.version > self.policy.version:
                    self.policy = NumpyPolicy.from_parameters(params)   # validates it
            except ValueError as exc:
                print(f'policy_runner: policy ignored: {exc}', file=sys.stderr, flush=True)
        graph.create_sealed_subscription(robot.node, PolicyParameters, topic, on_policy,
                                         graph.LATCHED_QOS, lambda reason, detail: None)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self._to_env(self.policy.act(obs), self.low, self.high)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog='ros2 run rpe_learner_node policy_runner',
                                 description='Drive a robot over its topics with a trained '
                                             'policy (see the module docstring).')
    ap.add_argument('--robot', required=True, metavar='YAML', help='the robot YAML training '
                    'used (--env ros:YAML)')
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument('--actor', metavar='PT', help='TorchScript actor (rpe-eval --export)')
    src.add_argument('--follow-policy', action='store_true',
                     help="follow the live policy topic of a running learner")
    ap.add_argument('--namespace', default='', help='the run\'s ROS namespace, with '
                    '--follow-policy (train prints it; default: none)')
    ap.add_argument('--episodes', type=int, default=10, help='episodes, then a summary; '
                    '0 = until Ctrl-C (10)')
    ap.add_argument('--safe-action', type=float, nargs='+', metavar='X',
                    help='action held while a topic is stale (default: zeros)')
    ap.add_argument('--stale-exit', type=float, default=10.0,
                    help='s a topic may stay stale before the runner stops with exit 1 (10)')
    return ap


def run_episode(robot, policy, limit, safe, stale_exit: float) -> tuple[float, int]:
    from rpe_sim_node.topic_env import TopicError

    obs = robot.reset()
    total, n, stale_since = 0.0, 0, None
    while limit is None or n < limit:
        try:
            obs, reward, terminated = robot.step(policy(obs))
        except TopicError as exc:
            now = time.monotonic()
            stale_since = stale_since or now
            print(f'policy_runner: holding the safe action {safe.tolist()}: {exc}',
                  file=sys.stderr, flush=True)
            if now - stale_since > stale_exit:
                raise TopicError(f'stale for {now - stale_since:.0f} s, stopping: {exc}') \
                    from None
            robot.send(safe)
            try:
                obs = robot.reset()         # the episode is over; start again when it answers
            except TopicError:
                pass
            total, n = 0.0, 0
            continue
        stale_since = None
        total += reward
        n += 1
        if terminated:
            break
    return total, n


def main(argv=None) -> int:
    import rclpy
    args = build_parser().parse_args(rclpy.utilities.remove_ros_args(
        sys.argv[1:] if argv is None else list(argv)))
    from rpe_sim_node.topic_env import TopicError, TopicRobot, load_robot_config

    try:
        config = load_robot_config(args.robot)
    except ValueError as exc:
        print(f'policy_runner: {exc}', file=sys.stderr)
        return 2
    safe = np.zeros(config.act_dim) if args.safe_action is None else \
        np.asarray(args.safe_action, dtype=np.float64)
    if safe.shape != (config.act_dim,):
        print(f'policy_runner: --safe-action needs {config.act_dim} values', file=sys.stderr)
        return 2
    robot = TopicRobot(config, node_name='policy_runner')
    returns = []
    try:
        if args.actor:
            try:
                policy = TorchScriptPolicy(args.actor)
            except (OSError, RuntimeError, ValueError) as exc:
                print(f'policy_runner: cannot load {args.actor}: {exc}'.splitlines()[0],
                      file=sys.stderr)
                return 2
            if policy.meta.get('obs_dim', config.obs_dim) != config.obs_dim:
                print(f'policy_runner: {args.actor} takes {policy.meta["obs_dim"]} observation '
                      f'values, {args.robot} gives {config.obs_dim}', file=sys.stderr)
                return 2
        else:
            policy = LivePolicy(robot, args.namespace, config.action_low, config.action_high)
            if not robot.spin_until(lambda: policy.policy is not None, config.connect_timeout):
                print(f'policy_runner: no policy on the policy topic within '
                      f'{config.connect_timeout:g} s', file=sys.stderr)
                return 1
        episode = 0
        while args.episodes == 0 or episode < args.episodes:
            ret, length = run_episode(robot, policy, config.max_episode_steps, safe,
                                      args.stale_exit)
            returns.append(ret)
            print(json.dumps({'episode': episode, 'return': ret, 'length': length}),
                  flush=True)
            episode += 1
        print(json.dumps({'episodes': len(returns), 'return_mean': float(np.mean(returns)),
                          'return_std': float(np.std(returns))}), flush=True)
        return 0
    except TopicError as exc:
        print(f'policy_runner: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        try:
            robot.send(safe)
        except Exception:
            pass
        robot.close()


if __name__ == '__main__':
    sys.exit(main())
