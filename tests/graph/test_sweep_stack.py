"""rpe-sweep --stack: each grid task runs the whole ROS stack on its own DDS domain."""
from __future__ import annotations

import json
import re

import pytest

from rpe_core import sweeps
from rpe_core.cli import sweep as sweep_cli
from rpe_core.training.run_dir import read_csv

pytestmark = [pytest.mark.graph, pytest.mark.slow]


def test_two_stacks_run_side_by_side_on_their_own_domains(tmp_path, monkeypatch, capsys):
    # The machine's own domain locks (not a private directory): the two stacks must not
    # take a domain that another test session, sweep or stack on this machine holds.
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    out = tmp_path / 'grid'
    argv = ['--stack', '--envs', 'Pendulum-v1', '--buffers', 'uniform', 'rpe',
            '--seeds', '0', '--steps', '400', '--out', str(out), '--num-cpus', '2',
            '--refresh', '1', '--start-steps', '200', '--eval-every', '200',
            '--eval-episodes', '1', '--set', 'agent.hidden=[32,32]',
            '--set', 'agent.batch_size=32']
    assert sweep_cli.main(argv) == 0
    domains = []
    for buf in ('uniform', 'rpe'):
        d = sweeps.Run('Pendulum-v1', 'td3', buf, 0).path(out)
        summary = json.loads((d / 'summary.json').read_text())
        assert summary['mode'] == 'ros2-stack' and summary['steps'] == 400
        assert [int(r['step']) for r in read_csv(d / 'eval.csv')][-1] == 400
        assert (d / 'bag' / 'metadata.yaml').is_file()        # its own bag, in its run
        log = (d / 'sweep.log').read_text()
        assert 'ros2 run rpe_learner_node train' in log
        domains += sorted({int(x) for x in re.findall(r'ROS_DOMAIN_ID=(\d+)', log)})
    assert len(domains) == 2 and len(set(domains)) == 2       # both ran, never on one domain
    assert all(1 <= x <= 100 for x in domains)
    assert '(n=1)' in (out / 'report' / 'report.md').read_text()
