"""rpe-sweep: the grid on a real local Ray, run directories, the report, resuming, retries."""
from __future__ import annotations

import csv
import json
import os
import sys

import pytest

from rpe_core import sweeps
from rpe_core.cli import sweep as sweep_cli
from rpe_core.training.run_dir import read_csv, read_evaluations

# A tiny grid: Pendulum-v1 (200-step episodes), 200 random steps then 200 updates on
# small networks; checkpoints at each episode end from step 200 on.
STEPS = 400
TRAIN_FLAGS = ['--start-steps', '200', '--eval-every', '200', '--eval-episodes', '1',
               '--checkpoint-every', '200', '--set', 'agent.hidden=[32,32]',
               '--set', 'agent.batch_size=32', '--set', 'buffer_size=1000']


def _sweep_argv(out, buffers=('uniform', 'rpe'), seeds=('0-1',)):
    return ['--envs', 'Pendulum-v1', '--algos', 'td3', '--buffers', *buffers,
            '--seeds', *seeds, '--steps', str(STEPS), '--out', str(out), '--num-cpus', '2',
            '--refresh', '0.5', '--seeds-per-task', '1', *TRAIN_FLAGS]   # one process per run


def test_seeds_per_task_default_is_the_measured_one():
    assert sweep_cli.build_parser().parse_args(
        ['--envs', 'A', '--buffers', 'rpe', '--seeds', '0', '--steps', '1', '--out', 'x']
    ).seeds_per_task == sweep_cli.SEEDS_PER_TASK == 4


def test_grid_order_and_commands(tmp_path):
    runs = sweeps.grid(['A-v4', 'B-v4'], ['td3'], ['uniform', 'rpe'], [0, 1])
    assert len(runs) == 8
    assert [r.seed for r in runs[:4]] == [0] * 4          # seed-major
    r = runs[0]
    assert r.path(tmp_path) == tmp_path / 'A-v4' / 'td3-uniform' / 'seed_0'
    fresh = sweeps.command(r, tmp_path, 500, ['--eval-every', '100'], False, 'new')
    assert fresh[:3] == [sys.executable, '-m', 'rpe_core.cli.train']
    assert fresh[3:] == ['--algo', 'td3', '--buffer', 'uniform', '--env', 'A-v4',
                         '--seed', '0', '--steps', '500', '--out', str(r.path(tmp_path)),
                         '--eval-every', '100', '--no-progress']
    resume = sweeps.command(r, tmp_path, 500, [], True, 'resume')
    assert resume == ['ros2', 'run', 'rpe_learner_node', 'train', '--resume',
                      str(r.path(tmp_path)), '--steps', '500',
                      '--bag', str(r.path(tmp_path) / 'bag'), '--no-progress']
    assert '--bag' not in sweeps.command(r, tmp_path, 500, ['--no-record'], True, 'new')
    # a task's threads follow its CPUs, unless passed through
    assert sweeps.command(r, tmp_path, 500, [], False, 'new', threads=2)[-3:] \
        == ['--threads', '2', '--no-progress']
    assert sweeps.command(r, tmp_path, 500, ['--threads=1'], False, 'new', threads=2)[-2:] \
        == ['--threads=1', '--no-progress']
    # several new seeds of one group: one rpe-train --seeds process over the group directory
    r1 = sweeps.Run('A-v4', 'td3', 'uniform', 1)
    both = sweeps.command([r, r1], tmp_path, 500, [], False, 'new', threads=1)
    assert both[3:] == ['--algo', 'td3', '--buffer', 'uniform', '--env', 'A-v4',
                        '--seeds', '0', '1', '--steps', '500',
                        '--out', str(tmp_path / 'A-v4' / 'td3-uniform'),
                        '--threads', '1', '--no-progress']
    assert sweeps.task_log([r, r1], tmp_path) == tmp_path / 'A-v4' / 'td3-uniform' \
        / 'sweep-seeds_0-1.log'
    assert sweeps.task_log(r, tmp_path) == r.path(tmp_path) / 'sweep.log'
    for bad in (dict(stack=True, state='new'), dict(stack=False, state='resume')):
        with pytest.raises(ValueError):
            sweeps.command([r, r1], tmp_path, 500, [], **bad)
    with pytest.raises(ValueError):
        sweeps.command([r, runs[1]], tmp_path, 500, [], False, 'new')   # two groups


def test_bad_arguments_are_refused_before_anything_runs(tmp_path, capsys):
    base = ['--envs', 'Pendulum-v1', '--buffers', 'uniform', '--steps', '10',
            '--out', str(tmp_path / 'g')]
    assert sweep_cli.main(base + ['--seeds', '0', '--seed', '3']) == 2
    assert '--seed is set per run' in capsys.readouterr().err
    assert sweep_cli.main(base + ['--seeds', '0', '--no-such-flag']) == 2
    assert 'does not accept --no-such-flag' in capsys.readouterr().err
    assert sweep_cli.main(base + ['--seeds', '3-1']) == 2
    assert 'bad seed' in capsys.readouterr().err
    assert not (tmp_path / 'g').exists()


def _listening(families=('tcp', 'tcp6')) -> set:
    """(local address hex, port) of every listening TCP socket on this machine."""
    out = set()
    for fam in families:
        with open(f'/proc/net/{fam}') as fh:
            next(fh)
            for line in fh:
                f = line.split()
                if f[3] == '0A':                  # TCP_LISTEN
                    out.add((fam, f[1]))
    return out


def _loopback(fam, local) -> bool:
    addr = local.split(':')[0]
    if fam == 'tcp':
        return addr == '0100007F'                 # 127.0.0.1, little-endian hex
    return addr in ('00000000000000000000000001000000',     # ::1
                    '0000000000000000FFFF00000100007F')     # ::ffff:127.0.0.1


def test_local_ray_listens_on_loopback_only():
    before = _listening()
    ray = sweeps.start_ray(None, 1)
    try:
        assert ray.util.get_node_ip_address() == '127.0.0.1'
        assert ray.get(ray.remote(lambda: 41 + 1).remote()) == 42
        new = _listening() - before
        assert new, 'Ray opened no listening socket?'
        exposed = [(fam, local) for fam, local in new if not _loopback(fam, local)]
        assert not exposed, exposed
    finally:
        ray.shutdown()


def _partial_run(out, buffer, seed, interrupt_at):
    """An interrupted rpe-train run in the sweep's layout (checkpoints from step 200)."""
    from rpe_core.cli.train import build_parser, config_from_args
    from rpe_core.training.loop import train
    run = sweeps.Run('Pendulum-v1', 'td3', buffer, seed)
    argv = sweeps.command(run, out, STEPS, TRAIN_FLAGS, False, 'new')[3:]
    config, path, _ = config_from_args(build_parser().parse_args(argv))
    s = train(config, path, progress=False, interrupt_at=interrupt_at)
    assert s['interrupted'] and not (path / 'summary.json').exists()
    return path


def test_tiny_grid_runs_reports_and_resumes(tmp_path, capsys):
    out = tmp_path / 'grid'
    interrupted = _partial_run(out, 'uniform', 1, interrupt_at=300)   # checkpoint at 200
    assert sweeps.run_state(interrupted, STEPS) == 'resume'
    early = _partial_run(out, 'rpe', 0, interrupt_at=150)            # no checkpoint yet
    assert sweeps.run_state(early, STEPS) == 'restart'

    assert sweep_cli.main(_sweep_argv(out)) == 0
    printed = capsys.readouterr().out
    runs = sweeps.grid(['Pendulum-v1'], ['td3'], ['uniform', 'rpe'], [0, 1])
    for r in runs:
        d = r.path(out)
        s = json.loads((d / 'summary.json').read_text())
        assert s['steps'] == STEPS and s['seed'] == r.seed and s['buffer'] == r.buffer
        assert [int(row['step']) for row in read_csv(d / 'eval.csv')] == [0, 200, 400]
        assert read_evaluations(d)['results'].shape == (3, 1)
        assert (d / 'sweep.log').is_file() and (d / 'checkpoints').is_dir()
    # the interrupted run was continued from its checkpoint, not restarted
    assert json.loads((interrupted / 'summary.json').read_text())['resumed_from'] == 200
    assert '--resume' in (interrupted / 'sweep.log').read_text()
    # the one with nothing to resume from was set aside (kept) and run from the start
    assert json.loads((early / 'summary.json').read_text())['resumed_from'] is None
    kept = list((out / '.partial' / 'Pendulum-v1' / 'td3-rpe').glob('seed_0-*'))
    assert len(kept) == 1 and (kept[0] / 'eval.csv').is_file()
    status = json.loads((out / 'sweep.json').read_text())
    assert [e['state'] for e in status['runs']] == ['done'] * 4 and status['failures'] == []
    # the progress view showed the grid; the report has both groups with 2 seeds and a CI
    assert 'Pendulum-v1 td3/uniform' in printed and '4/4 finished' in printed
    with open(out / 'report' / 'report.csv') as fh:
        rows = {r['buffer']: r for r in csv.DictReader(fh)}
    assert set(rows) == {'uniform', 'rpe'}
    assert all(r['n_seeds'] == '2' and r['seeds'] == '0 1' and float(r['ci95']) > 0
               for r in rows.values())
    assert '(n=2)' in (out / 'report' / 'report.md').read_text()
    assert (out / 'report' / 'curves_Pendulum-v1.png').read_bytes()[:4] == b'\x89PNG'

    # a second invocation finds every run finished: nothing is started or rewritten
    mtimes = {r: os.stat(r.path(out) / 'eval.csv').st_mtime_ns for r in runs}
    assert sweep_cli.main(_sweep_argv(out)) == 0
    assert '4 skipped' in capsys.readouterr().out
    assert all(os.stat(r.path(out) / 'eval.csv').st_mtime_ns == t for r, t in mtimes.items())
    assert [e['state'] for e in json.loads((out / 'sweep.json').read_text())['runs']] \
        == ['skip'] * 4


def test_seeds_per_task_batches_new_seeds_and_resumes_the_others_alone(tmp_path, capsys):
    out = tmp_path / 'grid'
    resumed = _partial_run(out, 'rpe', 2, interrupt_at=300)          # checkpoint at 200
    argv = _sweep_argv(out, buffers=('rpe',), seeds=('0-2',)) + ['--seeds-per-task', '2']
    assert sweep_cli.main(argv + ['--no-report']) == 0
    runs = sweeps.grid(['Pendulum-v1'], ['td3'], ['rpe'], [0, 1, 2])
    group_log = out / 'Pendulum-v1' / 'td3-rpe' / 'sweep-seeds_0-1.log'
    assert '--seeds 0 1 ' in group_log.read_text()
    for r in runs:
        s = json.loads((r.path(out) / 'summary.json').read_text())
        assert s['steps'] == STEPS and s['seed'] == r.seed
        assert [int(row['step']) for row in read_csv(r.path(out) / 'eval.csv')] == [0, 200, 400]
        # seeds 0 and 1 were trained together; seed 2 continued alone from its checkpoint
        assert s.get('seed_batch') == ([0, 1] if r.seed < 2 else None), s
    assert json.loads((resumed / 'summary.json').read_text())['resumed_from'] == 200
    assert '--resume' in (resumed / 'sweep.log').read_text()
    status = json.loads((out / 'sweep.json').read_text())
    assert [e['state'] for e in status['runs']] == ['done'] * 3
    assert status['runs'][0]['result']['log'] == str(group_log)


def test_a_failing_run_is_retried_once_and_listed(tmp_path, capsys):
    out = tmp_path / 'grid'
    run = sweeps.Run('Pendulum-v1', 'td3', 'uniform', 0)
    bad = run.path(out)
    bad.mkdir(parents=True)
    # a run directory whose config disagrees with the sweep's flags: --resume refuses it
    (bad / 'config.yaml').write_text('algo: td3\nbuffer: uniform\nenv: Pendulum-v1\n'
                                     'seed: 0\nagent: {hidden: [64, 64]}\n')
    (bad / 'checkpoints').mkdir()
    (bad / 'checkpoints' / 'latest').write_text('step_200\n')
    rc = sweep_cli.main(_sweep_argv(out, buffers=('uniform',), seeds=('0',)) + ['--no-report'])
    assert rc == 1
    err = capsys.readouterr().err
    assert 'FAILED Pendulum-v1 td3/uniform seed 0' in err and str(bad / 'sweep.log') in err
    status = json.loads((out / 'sweep.json').read_text())
    assert [f['seed'] for f in status['failures']] == [0]
    assert status['failures'][0]['attempts'] == 2 and status['failures'][0]['result']['rc'] != 0
    log = (bad / 'sweep.log').read_text()
    assert log.count('$ ') == 2 and 'rpe-train: cannot change' in log
    assert (bad / 'config.yaml').read_text().endswith('[64, 64]}\n')   # nothing lost


def test_stack_tasks_each_hold_their_own_ros_domain(tmp_path, monkeypatch):
    monkeypatch.setenv('RPE_DOMAIN_LOCK_DIR', str(tmp_path / 'locks'))
    probe = [sys.executable, '-c', 'import os; print("domain", os.environ["ROS_DOMAIN_ID"], '
             'os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"])']
    import fcntl
    (tmp_path / 'locks').mkdir(mode=0o700)   # a lock directory must be private
    held = open(tmp_path / 'locks' / '1.lock', 'w')
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)   # domain 1 is taken by someone else
    res = sweeps.execute(probe, str(tmp_path / 'run' / 'sweep.log'), stack=True)
    assert res['rc'] == 0 and res['domain'] == 2
    assert 'domain 2 LOCALHOST' in (tmp_path / 'run' / 'sweep.log').read_text()
    res2 = sweeps.execute(probe, str(tmp_path / 'run2' / 'sweep.log'), stack=True)
    assert res2['domain'] == 2                          # released when the task ended
    held.close()
    missing = sweeps.execute(['/nonexistent/ros2'], str(tmp_path / 'run3' / 'sweep.log'),
                            stack=False)
    assert missing['rc'] == 127 and 'cannot start' in (tmp_path / 'run3' / 'sweep.log').read_text()


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for pid in os.listdir('/proc'):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f'/proc/{pid}/cmdline', 'rb') as fh:
                if text.encode() in fh.read():
                    pids.append(int(pid))
        except OSError:
            pass
    return pids


def test_sigterm_stops_the_grid_cleanly_and_leaves_it_resumable(tmp_path):
    import signal
    import subprocess
    import time
    out = tmp_path / 'grid'
    argv = [sys.executable, '-m', 'rpe_core.cli.sweep'] + _sweep_argv(
        out, buffers=('uniform',), seeds=('0',))
    argv[argv.index(str(STEPS))] = '20000'          # far more than the test waits for
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    run_dir = sweeps.Run('Pendulum-v1', 'td3', 'uniform', 0).path(out)
    try:
        deadline = time.monotonic() + 120
        while not sweeps.has_checkpoint(run_dir):     # a run is going and can be resumed
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130 and b'run the same command again' in err, err[-3000:]
    time.sleep(2)
    assert _processes_mentioning(str(run_dir)) == []   # no run outlives the sweep
    assert sweeps.run_state(run_dir, 20000) == 'resume'
    status = json.loads((out / 'sweep.json').read_text())
    assert [e['state'] for e in status['runs']] == ['stopped']


def test_a_committed_study_run_is_skipped_and_an_unfinished_one_is_not(tmp_path):
    """What scripts/commit-finished-runs commits of a run (config.yaml, eval.csv,
    train.csv, summary.json, evaluations.npz; no checkpoints) is a finished run to
    rpe-sweep in any clone; a shorter or interrupted summary is not."""
    import json

    run = sweeps.Run('HalfCheetah-v4', 'td3', 'rpe', 0)
    d = run.path(tmp_path)
    d.mkdir(parents=True)
    for f in ('config.yaml', 'eval.csv', 'train.csv', 'evaluations.npz'):
        (d / f).write_text('x')
    (d / 'summary.json').write_text(json.dumps({'steps': 200000, 'interrupted': False}))
    assert sweeps.run_state(d, 200000) == 'done'
    assert sweeps.run_state(d, 300000) == 'restart'     # extending needs its checkpoints
    (d / 'summary.json').write_text(json.dumps({'steps': 200000, 'interrupted': True}))
    assert sweeps.run_state(d, 200000) == 'restart'
