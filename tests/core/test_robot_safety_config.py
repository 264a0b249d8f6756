"""The robot YAML's safety: section: every bad value is one line naming the key (and
``rpe-train`` exits 2 with it); a NaN never passes as a limit."""
from __future__ import annotations

import math
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
ROBOT_YAML = REPO / 'examples' / 'pendulum_robot' / 'robot.yaml'
NAN = float('nan')


def load(safety):
    from rpe_topic_env import load_robot_config
    return load_robot_config(ROBOT_YAML, {'safety': safety})


@pytest.mark.parametrize('safety, message', [
    ({'safe_action': [NAN]}, 'safety.safe_action must be finite, got [nan]'),
    ({'safe_action': [0.0, 0.0]}, 'safety.safe_action needs 1 values (one per action)'),
    ({'safe_action': [3.5]}, 'safety.safe_action [3.5] is outside the action bounds'),
    ({'max_action_delta': [NAN]}, 'safety.max_action_delta must be finite'),
    ({'max_action_delta': [0.0]}, 'safety.max_action_delta must be positive'),
    ({'max_action_delta': [-1.0]}, 'safety.max_action_delta must be positive'),
    ({'max_action_delta': [0.1, 0.1]}, 'safety.max_action_delta needs 1 values'),
    ({'warmup_action_scale': NAN}, 'safety.warmup_action_scale must be a finite number'),
    ({'warmup_action_scale': 0}, 'safety.warmup_action_scale must be in (0, 1]'),
    ({'warmup_action_scale': 1.5}, 'safety.warmup_action_scale must be in (0, 1]'),
    ({'enable': {'timeout': 1}}, 'safety.enable needs topic'),
    ({'enable': {'topic': '/enable', 'timeout': NAN}}, 'safety.enable.timeout must be a '
                                                       'finite number'),
    ({'enable': {'topic': '/enable', 'timeout': 0}}, 'safety.enable.timeout must be positive'),
    ({'estop': {'topic': '/estop', 'timeout': 1}}, "safety.estop: unknown key(s) ['timeout']"),
    ({'observation_limits': [{'index': 1, 'low': NAN}]},
     'safety.observation_limits[0].low must be a finite number, got nan'),
    ({'observation_limits': [{'index': 1, 'low': 0.5, 'high': -0.5}]},
     'safety.observation_limits[0]: low must be below high, got 0.5 / -0.5'),
    ({'observation_limits': [{'index': 4, 'high': 1}]}, 'index must be an int in [0, 4)'),
    ({'observation_limits': [{'joint': 'elbow', 'field': 'position', 'high': 1}]},
     "no observed position of joint 'elbow'"),
    ({'observation_limits': [{'index': 0}]}, 'needs low, high or both'),
    ({'restart': 'yes'}, 'safety.restart must be true or false'),
    ({'speed_limit': 1}, "safety: unknown key(s) ['speed_limit']"),
])
def test_a_bad_safety_value_is_one_line_naming_the_key(safety, message):
    with pytest.raises(ValueError, match=re.escape(message)) as info:
        load(safety)
    assert '\n' not in str(info.value)


def test_the_safety_section_is_parsed_per_component_and_per_joint():
    s = load({'safe_action': [0.5], 'max_action_delta': [0.25], 'warmup_action_scale': 0.2,
              'enable': {'topic': '/enable', 'timeout': 0.3}, 'estop': {'topic': '/estop'},
              'observation_limits': [{'index': 0, 'low': -0.9, 'high': 0.9},
                                     {'joint': 'hinge', 'field': 'velocity', 'high': 4.0}],
              'restart': False}).safety
    assert s.safe_action.tolist() == [0.5] and s.max_action_delta.tolist() == [0.25]
    # observation order: slider, hinge positions; slider, hinge velocities
    assert s.obs_low.tolist() == [-0.9, -math.inf, -math.inf, -math.inf]
    assert s.obs_high.tolist() == [0.9, math.inf, math.inf, 4.0]
    assert (s.enable_topic, s.enable_timeout, s.estop_topic, s.restart) == \
        ('/enable', 0.3, '/estop', False)
    low, high = s.warmup_band(np.array([-3.0]), np.array([3.0]))
    assert low.tolist() == pytest.approx([-0.1]) and high.tolist() == pytest.approx([1.1])
    default = load(None).safety                    # no section: today's behaviour
    assert default.safe_action.tolist() == [0.0] and default.max_action_delta is None
    assert default.warmup_band(np.array([-3.0]), np.array([3.0]))[0].tolist() == [-3.0]


def test_no_limit_passes_a_nan_observation_and_the_delta_clamp_holds():
    from rpe_topic_env.safety import ActionDeltaLimiter, ObservationLimits
    limits = ObservationLimits(np.array([-1.0, -np.inf]), np.array([1.0, np.inf]))
    assert limits.violation(np.array([0.0, 1e9])) == ''
    assert 'observation[1] = nan left its limits' in limits.violation(np.array([0.0, NAN]))
    assert 'observation[0] = 1.5' in limits.violation(np.array([1.5, 0.0]))
    clamp = ActionDeltaLimiter(np.array([0.25]))
    assert clamp.limit(np.array([3.0]), np.array([0.0])).tolist() == [0.25]
    assert clamp.limit(np.array([0.1]), np.array([0.0])).tolist() == [0.1]
    assert clamp.clamps == 1


def test_rpe_train_exits_2_with_one_line_on_a_nan_limit(tmp_path):
    d = yaml.safe_load(ROBOT_YAML.read_text())
    d['safety'] = {'max_action_delta': [NAN]}
    bad = tmp_path / 'robot.yaml'
    bad.write_text(yaml.safe_dump(d))
    (tmp_path / 'pendulum_task.py').write_text((ROBOT_YAML.parent / 'pendulum_task.py')
                                               .read_text())
    result = subprocess.run(['rpe-train', '--env', f'ros:{bad}', '--out', str(tmp_path / 'o'),
                             '--no-progress'], capture_output=True, text=True, timeout=120)
    lines = [x for x in result.stderr.splitlines() if x.strip()]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert 'safety.max_action_delta must be finite, got [nan]' in lines[0]


def test_a_failed_safe_stop_at_exit_is_an_error_not_silence(caplog):
    """The guard that makes the safe action the last command says so at ERROR when that
    send fails (the robot was never closed, so it may still hold the policy's command)."""
    import logging

    from rpe_topic_env.safety import LastCommandGuard

    def send_safe():
        raise RuntimeError('context is not valid')
    guard = LastCommandGuard(send_safe)
    try:
        with caplog.at_level(logging.ERROR):
            guard._at_exit()
    finally:
        guard.release()
    assert [r.levelno for r in caplog.records] == [logging.ERROR]
    assert 'safe action could not be sent' in caplog.text
    assert 'RuntimeError: context is not valid' in caplog.text
