"""The stack writes rpe-train's run directory: the same train.csv columns, the same
checkpoints/step_<N>/ (every --checkpoint-every env steps), read by rpe-eval and
rpe-report as an rpe-train run is."""
from __future__ import annotations

import json
import math
import subprocess

import pytest

pytestmark = pytest.mark.graph


def test_a_stack_run_reads_as_an_rpe_train_run(spawn, tmp_path, capsys):
    from rpe_core.cli import eval as eval_cli, report, train as trainer
    from rpe_core.training.checkpoint import list_checkpoints, load_checkpoint
    from rpe_core.training.run_dir import TRAIN_COLUMNS, read_csv

    out = tmp_path / 'run'
    proc = spawn(['ros2', 'run', 'rpe_learner_node', 'train', '--algo', 'td3', '--buffer', 'rpe',
                  '--env', 'Hopper-v5', '--steps', '2000', '--start-steps', '500',
                  '--eval-every', '1000', '--eval-episodes', '2', '--seed', '2',
                  '--checkpoint-every', '500', '--out', str(out), '--no-record',
                  '--no-progress', '--namespace', '/rpe_run_dir',
                  '--set', 'agent.batch_size=64', '--set', 'agent.hidden=[64,64]'],
                 name='train')
    assert proc.popen.wait(400) == 0, proc.log()[-3000:]

    # train.csv: rpe-train's columns, with the sims' training episodes.
    header = (out / 'train.csv').read_text().splitlines()[0].split(',')
    assert header == TRAIN_COLUMNS
    rows = read_csv(out / 'train.csv')
    # a row once replay/stats (every 0.5 s) reach each 1000 steps, and one at the end
    assert len(rows) == 2 and 1000 <= rows[0]['step'] < 1300 and rows[1]['step'] == 2000, rows
    assert 0 < rows[0]['episodes'] < rows[1]['episodes'], rows
    # Hopper's random-policy episodes are short: every row has some that ended.
    assert all(math.isfinite(r['episode_return']) for r in rows), rows

    # checkpoints/step_<N>/ every 500 env steps (the first batch drawn at or after each
    # multiple; the limiter keeps it within error_buffer + in flight of it), the last
    # two kept, as rpe-train keeps them; the final one at exit.
    steps = [s for s, _ in list_checkpoints(out)]
    assert len(steps) == 2 and 1500 <= steps[0] < 1520 and 1900 <= steps[1] <= 2000, steps
    latest = load_checkpoint(out)
    assert latest.step == steps[1] and latest.state['mode'] == 'ros2-stack'
    assert latest.state['config']['checkpoint_every'] == 500
    assert int(latest.agent_state['updates']) >= 1300
    assert (out / 'checkpoints' / 'replay.npz').is_file()   # the replay node's buffer

    # rpe-eval reads it
    capsys.readouterr()
    assert eval_cli.main([str(out), '--episodes', '2', '--json']) == 0
    evaluated = json.loads(capsys.readouterr().out)
    assert evaluated['layout'] == 'stack' and evaluated['step'] == steps[1]
    assert evaluated['env'] == 'Hopper-v5' and len(evaluated['returns']) == 2
    assert all(math.isfinite(r) for r in evaluated['returns'])

    # rpe-report reads it
    assert report.main([str(out), '--out', str(tmp_path / 'report'), '--no-plots']) == 0
    table = (tmp_path / 'report' / 'report.md').read_text()
    assert 'Hopper-v5' in table and 'rpe (stack)' in table and '(n=1)' in table, table

    # rpe-train --resume says, in one line, that this run continues with the stack
    capsys.readouterr()
    assert trainer.main(['--resume', str(out), '--no-progress']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'is a ROS stack run' in err[0] and '--resume' in err[0], err


def test_train_resume_of_an_rpe_train_run_says_which_tool_continues_it(ros_domain, tmp_path):
    from rpe_core.config import TrainConfig
    from rpe_core.training.run_dir import RunDir

    run = RunDir(tmp_path / 'run', tensorboard=False)
    run.write_config({**TrainConfig().to_dict(), 'meta': {'torch_threads': 1}})
    run.log_eval(0, 1.0, 0.0, 1)
    run.close()
    result = subprocess.run(['ros2', 'run', 'rpe_learner_node', 'train', '--resume',
                             str(tmp_path / 'run'), '--no-progress'],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and 'is an rpe-train run' in lines[0], lines
    assert 'rpe-train --resume' in lines[0]
