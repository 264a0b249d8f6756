"""tests/cli: ros2_lite (tools/ros2_lite) importable, and a runner for tools/bin/ros2."""
import pathlib
import sys

import pytest

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1] / 'tools' / 'ros2_lite'))
sys.path.insert(0, str(HERE))

from _ros2cli import run_ros2  # noqa: E402


@pytest.fixture
def ros2():
    """``ros2(*args, env=None, timeout=60, check=False)`` runs tools/bin/ros2 to completion."""
    return run_ros2
