"""RunDir's evaluations.npz: every evaluation episode, SB3's layout, cut on resume."""
from __future__ import annotations

import numpy as np
import pytest

from rpe_core.training.run_dir import RunDir, read_csv, read_evaluations


def _log(rd, step, returns, lengths):
    r = np.asarray(returns, dtype=np.float64)
    return rd.log_eval(step, r.mean(), r.std(), r.size, episode_returns=r,
                       episode_lengths=lengths)


def test_evaluations_npz_has_sb3_layout_and_survives_reopening(tmp_path):
    with RunDir(tmp_path, tensorboard=False) as rd:
        _log(rd, 0, [1.0, 2.0, 3.0], [10, 20, 30])
        _log(rd, 500, [4.0, 5.0, 9.0], [1000, 1000, 7])
    with np.load(tmp_path / 'evaluations.npz', allow_pickle=False) as z:
        assert sorted(z.files) == ['ep_lengths', 'results', 'timesteps']
        assert z['timesteps'].tolist() == [0, 500]
        assert z['results'].tolist() == [[1.0, 2.0, 3.0], [4.0, 5.0, 9.0]]
        assert z['ep_lengths'].tolist() == [[10, 20, 30], [1000, 1000, 7]]
    assert [r['return_mean'] for r in read_csv(tmp_path / 'eval.csv')] == [2.0, 6.0]
    with RunDir(tmp_path, tensorboard=False) as rd:       # reopening appends
        _log(rd, 1000, [0.0, 0.0, 0.0], [5, 5, 5])
        assert rd.evaluations()['timesteps'].tolist() == [0, 500, 1000]


def test_resume_cuts_evaluations_at_the_checkpoint_step(tmp_path):
    with RunDir(tmp_path, tensorboard=False) as rd:
        for step in (0, 100, 200, 300):
            _log(rd, step, [step, step + 1.0], [1, 2])
    with RunDir(tmp_path, resume_step=150, tensorboard=False) as rd:
        assert rd.evaluations()['timesteps'].tolist() == [0, 100]
        _log(rd, 200, [7.0, 8.0], [3, 4])
    z = read_evaluations(tmp_path)
    assert z['timesteps'].tolist() == [0, 100, 200]
    assert z['results'][-1].tolist() == [7.0, 8.0]
    assert [int(r['step']) for r in read_csv(tmp_path / 'eval.csv')] == [0, 100, 200]


def test_a_changed_episode_count_is_refused_and_loses_nothing(tmp_path):
    with RunDir(tmp_path, tensorboard=False) as rd:
        _log(rd, 0, [1.0, 2.0], [1, 1])
        with pytest.raises(ValueError, match='2 episodes per evaluation, got 3'):
            _log(rd, 10, [1.0, 2.0, 3.0], [1, 1, 1])
    assert read_evaluations(tmp_path)['timesteps'].tolist() == [0]
    assert len(read_csv(tmp_path / 'eval.csv')) == 1


def test_rows_without_episodes_leave_no_npz(tmp_path):
    with RunDir(tmp_path, tensorboard=False) as rd:
        rd.log_eval(0, 1.0, 0.0, 1)
    assert not (tmp_path / 'evaluations.npz').exists()
    assert read_evaluations(tmp_path)['results'].shape == (0, 0)


def test_a_resumed_run_does_not_append_a_step_eval_csv_holds(tmp_path, capsys):
    """An evaluation logged at the checkpoint's step, then made again after the resume
    from that checkpoint: eval.csv and evaluations.npz keep one row of that step."""
    with RunDir(tmp_path, tensorboard=False) as rd:
        for step in (0, 100):
            _log(rd, step, [step, step + 1.0], [1, 2])
    with RunDir(tmp_path, resume_step=100, tensorboard=False) as rd:
        assert _log(rd, 100, [7.0, 8.0], [3, 4]) is None
        assert 'step 100 is evaluated already' in capsys.readouterr().err
        _log(rd, 200, [5.0, 6.0], [3, 4])
    assert [int(r['step']) for r in read_csv(tmp_path / 'eval.csv')] == [0, 100, 200]
    z = read_evaluations(tmp_path)
    assert z['timesteps'].tolist() == [0, 100, 200]
    assert z['results'][1].tolist() == [100.0, 101.0]
