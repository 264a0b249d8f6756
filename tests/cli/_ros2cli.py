"""Runner for tools/bin/ros2 in tests (imported by tests/cli/conftest.py and the tests)."""
import os
import pathlib
import subprocess

REPO = pathlib.Path(__file__).resolve().parents[2]
ROS2 = REPO / 'tools' / 'bin' / 'ros2'


def run_ros2(*args, timeout=60, env=None, check=False) -> subprocess.CompletedProcess:
    """Run ``tools/bin/ros2 ARGS`` to completion (on the test's ROS_DOMAIN_ID)."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    result = subprocess.run([str(ROS2), *map(str, args)], capture_output=True, text=True,
                            timeout=timeout, env=full_env, cwd=str(REPO))
    if check and result.returncode != 0:
        raise AssertionError(f'ros2 {" ".join(map(str, args))} failed ({result.returncode}):\n'
                             f'{result.stdout}\n{result.stderr}')
    return result


def start_ros2(*args, env=None) -> subprocess.Popen:
    """Start ``tools/bin/ros2 ARGS`` in the background (collect with ``finish``)."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.Popen([str(ROS2), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=full_env, cwd=str(REPO))


def finish(proc: subprocess.Popen, timeout=60) -> subprocess.CompletedProcess:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f'{proc.args} timed out:\n{out}\n{err}')
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
