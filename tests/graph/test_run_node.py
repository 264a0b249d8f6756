"""graph.run_node's stop path, in a real process."""
import signal
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.graph

NODE = Path(__file__).with_name('_slow_save_node.py')


def _wait_for(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.02)


def test_a_second_signal_does_not_cut_the_final_save(spawn, tmp_path):
    marker = tmp_path / 'final'
    proc = spawn([sys.executable, str(NODE), str(marker)], name='slow_save')
    _wait_for(lambda: 'spinning' in proc.log(), 60, 'the node to spin')
    proc.popen.send_signal(signal.SIGINT)
    _wait_for(lambda: marker.with_suffix('.started').exists() or not proc.alive(), 20,
              'the final save to start')
    proc.popen.send_signal(signal.SIGINT)     # Ctrl-C again, or a late KeyboardInterrupt
    proc.popen.send_signal(signal.SIGTERM)
    assert proc.popen.wait(20) == 0, proc.log()
    assert marker.read_text() == 'saved', proc.log()


def test_a_signal_inside_rclpys_cpp_is_a_stop_not_a_crash():
    """A SIGINT that lands inside a pybind11 call (take_response) surfaces as a SystemError
    whose cause is the KeyboardInterrupt: run_node takes it for the stop it is."""
    from rpe_graph.graph import caused_by_interrupt

    def take_response():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as interrupt:
            raise SystemError('<built-in method take_response> returned a result with an '
                              'exception set') from interrupt

    with pytest.raises(SystemError) as info:
        take_response()
    assert caused_by_interrupt(info.value)
    assert not caused_by_interrupt(SystemError('a real one'))
    try:
        try:
            raise ValueError('first')
        except ValueError:
            raise RuntimeError('while handling')
    except RuntimeError as exc:
        assert not caused_by_interrupt(exc)
