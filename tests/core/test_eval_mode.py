"""eval.csv's eval_mode: where the evaluation episodes ran (a second instance, or the
training env itself for one robot); runs written before the column existed still read."""
from __future__ import annotations

import csv
import shutil

import pytest

from rpe_core import envs
from rpe_core.reports import report
from rpe_core.config import TrainConfig
from rpe_core.training.loop import train
from rpe_core.training.run_dir import EVAL_COLUMNS, read_csv


def test_eval_mode_names_where_evaluations_ran():
    assert envs.eval_mode(False) == envs.EVAL_SECOND_INSTANCE == 'second_instance'
    assert envs.eval_mode(True) == envs.EVAL_TRAINING_ENV == 'training_env'
    assert EVAL_COLUMNS[-1] == 'eval_mode'


def test_a_new_run_says_second_instance_and_an_old_run_without_the_column_still_reports(
        tmp_path):
    config = TrainConfig.from_dict({'env': 'Pendulum-v1', 'steps': 300, 'start_steps': 100,
                                    'eval_every': 150, 'eval_episodes': 1,
                                    'checkpoint_every': 0, 'seed': 0,
                                    'agent': {'batch_size': 32, 'hidden': [32, 32]}})
    new = tmp_path / 'runs' / 'new'
    train(config, new, progress=False, threads=1)
    rows = read_csv(new / 'eval.csv')
    assert [r['step'] for r in rows] == [0, 150, 300]
    assert {r['eval_mode'] for r in rows} == {'second_instance'}
    # a run as written before eval_mode (the committed study's files): no such column
    old = tmp_path / 'runs' / 'old'
    shutil.copytree(new, old)
    with open(new / 'eval.csv', newline='') as fh:
        table = list(csv.DictReader(fh))
    with open(old / 'eval.csv', 'w', newline='') as fh:
        w = csv.DictWriter(fh, [c for c in EVAL_COLUMNS if c != 'eval_mode'],
                           extrasaction='ignore')
        w.writeheader()
        w.writerows(table)
    assert 'eval_mode' not in read_csv(old / 'eval.csv')[0]
    res = report([tmp_path / 'runs'], None)
    (group,) = res['summary']
    assert len(group['scores']) == 2, group           # both runs read
    assert group['scores'][0] == pytest.approx(group['scores'][1])
