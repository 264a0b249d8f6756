"""rpe-report: per-seed metric, mean and 95% CI across seeds, files written."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from rpe_core import report
from rpe_core.run_dir import RunDir


def _fake_run(path, env, algo, buf, seed, returns, eval_every=1000, stack=False):
    rd = RunDir(path, tensorboard=False)
    cfg = {'algo': algo, 'buffer': buf, 'env': env, 'seed': seed}
    if stack:                        # what `train` (the ROS stack) writes in its config.yaml
        cfg['meta'] = {'mode': 'ros2-stack', 'stack': {'sims': 1}}
    rd.write_config(cfg)
    for i, r in enumerate(returns):
        rd.log_eval(step=(i + 1) * eval_every, return_mean=r, return_std=1.0, episodes=10,
                    wall_time=float(i))
    rd.close()


def test_t_quantiles_match_tables():
    # Student t, 0.975 quantile, from standard tables.
    for df, ref in [(1, 12.7062), (2, 4.3027), (4, 2.7764), (9, 2.2622), (30, 2.0423)]:
        assert report.t_ppf(0.975, df) == pytest.approx(ref, abs=1e-4)
    assert report.t_ppf(0.025, 3) == pytest.approx(-report.t_ppf(0.975, 3))


def test_two_seeds_mean_and_ci(tmp_path, capsys):
    # seed 0: two early evaluations at 0 then ten at 100 -> last-10 mean 100
    # seed 1: two early evaluations at 1000 then ten at 200 -> last-10 mean 200
    _fake_run(tmp_path / 'runs' / 's0', 'Hopper-v5', 'td3', 'rpe', 0, [0, 0] + [100] * 10)
    _fake_run(tmp_path / 'runs' / 's1', 'Hopper-v5', 'td3', 'rpe', 1, [1000, 1000] + [200] * 10)
    # a single-seed group: CI n/a; its last-10 mean is mean(3..12) = 7.5
    _fake_run(tmp_path / 'runs' / 'u0', 'Hopper-v5', 'td3', 'uniform', 0, list(range(1, 13)))
    out = tmp_path / 'out'
    assert report.main([str(tmp_path / 'runs'), '--out', str(out)]) == 0
    printed = capsys.readouterr()
    res = report.report([tmp_path / 'runs'], None)
    by = {r['buffer']: r for r in res['summary']}
    rpe = by['rpe']
    assert rpe['n_seeds'] == 2 and rpe['scores'] == [100.0, 200.0]
    assert rpe['mean'] == pytest.approx(150.0)
    # hand-computed: s = std([100, 200], ddof=1) = 70.7107, s / sqrt(2) = 50,
    # t_{0.975, 1} = 12.7062 -> half-width 635.31
    assert rpe['std'] == pytest.approx(50 * math.sqrt(2))
    assert rpe['ci95'] == pytest.approx(12.7062 * 50, abs=0.01)
    uni = by['uniform']
    assert uni['n_seeds'] == 1 and uni['mean'] == pytest.approx(7.5) and uni['ci95'] is None
    md = (out / 'report.md').read_text()
    assert '150.0 ± 635.3 (n=2)' in md and '7.5 ± n/a (n=1)' in md
    assert '150.0 ± 635.3' in printed.out
    with open(out / 'report.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert {r['buffer'] for r in rows} == {'rpe', 'uniform'}
    r = next(r for r in rows if r['buffer'] == 'rpe')
    assert float(r['mean']) == 150.0 and float(r['ci95']) == pytest.approx(635.31, abs=0.01)
    assert r['seeds'] == '0 1'
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        assert 'matplotlib is not installed' in printed.err
        assert not list(out.glob('*.png'))
    else:
        pngs = list(out.glob('*.png'))
        assert [p.name for p in pngs] == ['curves_Hopper-v5.png']
        assert pngs[0].read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_smoothing_window_is_centred_and_never_runs_past_the_data():
    v = np.arange(1, 13, dtype=float)
    sm = report.smooth(v, 10)
    # ends: the window shrinks to the distance from the nearer end -> raw first/last points
    assert sm[0] == 1.0 and sm[-1] == 12.0
    assert sm[1] == pytest.approx(2.0)          # mean(1, 2, 3)
    assert sm[-2] == pytest.approx(11.0)        # mean(10, 11, 12)
    # interior: the full window, evaluations i-4 .. i+5 (10 points)
    assert sm[5] == pytest.approx(np.mean(v[1:11]))
    # a linear curve stays linear under a symmetric window (no lag, no drag)
    lin = np.linspace(0, 1000, 40)
    sl = report.smooth(lin, 9)
    np.testing.assert_allclose(sl, lin)
    assert report.smooth(v, 1).tolist() == v.tolist()
    # the paper's window for a 1M-step run evaluated every 10k (101 evaluations), less
    # for shorter curves, never below 1
    assert report.auto_window(101) == 10 and report.auto_window(1000) == 10
    assert report.auto_window(21) == 2 and report.auto_window(6) == 1
    assert report.auto_window(0) == 1


def test_curve_band_at_shared_steps():
    runs = [{'steps': np.array([1., 2., 3.]), 'returns': np.array([0., 0., 0.])},
            {'steps': np.array([1., 2., 3., 4.]), 'returns': np.array([2., 2., 2., 9.])}]
    steps, mean, std = report.curve(runs, 10)
    assert steps.tolist() == [1, 2, 3]           # steps all seeds share
    assert mean.tolist() == [1, 1, 1] and std.tolist() == [1, 1, 1]
    ps, pm = report.raw_points(runs)
    assert ps.tolist() == [1, 2, 3] and pm.tolist() == [1, 1, 1]


@pytest.mark.parametrize('window', [None, 10])
def test_a_short_run_is_plotted_ending_at_its_last_evaluation(tmp_path, window):
    # The case that hid the result: 60k steps evaluated every 10k, last evaluation 3496.
    # A trailing 10-window plotted it ending at the mean of all six (1609).
    matplotlib = pytest.importorskip('matplotlib')
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    returns = [-250.0, 230.0, 862.0, 1850.0, 2863.0, 3496.0]
    _fake_run(tmp_path / 'r', 'HalfCheetah-v4', 'td3', 'uniform', 0, returns, eval_every=10000)
    groups = report.group_runs([report.load_run(tmp_path / 'r')])
    fig, ax = plt.subplots()
    report.plot_env(ax, groups, 'HalfCheetah-v4', window)
    smoothed, points = ax.lines[0], ax.lines[1]
    assert smoothed.get_xdata()[-1] == 60000 and smoothed.get_ydata()[-1] == 3496.0
    assert points.get_ydata().tolist() == returns         # the raw points are drawn
    label = ax.get_legend().get_texts()[0].get_text()
    w = 1 if window is None else 10
    assert label.endswith(f'; {report.window_label(w)})')
    assert ('raw, no smoothing' in label) == (window is None)
    assert ('centred mean of 10 evals' in label) == (window == 10)
    # within the smoothing it states: each plotted value is the stated window's mean
    np.testing.assert_allclose(smoothed.get_ydata(), report.smooth(np.array(returns), w))
    plt.close(fig)


def test_at_step_cuts_every_run(tmp_path):
    _fake_run(tmp_path / 'a', 'Hopper-v4', 'td3', 'rpe', 0, [1, 2, 3, 4, 100, 100])
    res = report.report([tmp_path], None, last_n=2, at_step=4000)
    row = res['summary'][0]
    assert row['last_step'] == 4000 and row['scores'] == [3.5]
    assert 'at or before step 4000' in res['markdown']


def test_no_runs_is_an_error(tmp_path):
    assert report.main([str(tmp_path)]) == 2


def test_stack_runs_are_their_own_group_and_welch_tests_compare_groups(tmp_path):
    from scipy.stats import ttest_ind

    scores = {('uniform', False): [100, 110, 120], ('rpe', False): [200, 230, 260],
              ('rpe', True): [190, 240, 250]}
    for (buf, stack), values in scores.items():
        for seed, v in enumerate(values):
            name = f"{buf}{'-stack' if stack else ''}-{seed}"
            _fake_run(tmp_path / 'runs' / name, 'Hopper-v4', 'td3', buf, seed, [v] * 3,
                      stack=stack)
    res = report.report([tmp_path / 'runs'], tmp_path / 'out', last_n=3, plots=False)
    by = {r['label']: r for r in res['summary']}
    assert set(by) == {'uniform', 'rpe', 'rpe (stack)'}        # stack runs do not mix in
    assert by['rpe (stack)']['buffer'] == 'rpe' and by['rpe (stack)']['mode'] == 'stack'
    assert by['rpe (stack)']['scores'] == [190.0, 240.0, 250.0]

    def welch(a, b):
        return ttest_ind(a, b, equal_var=False).pvalue
    assert by['uniform']['p_vs_baseline'] is None and by['uniform']['p_vs_in_process'] is None
    assert by['rpe']['p_vs_baseline'] == pytest.approx(welch([200, 230, 260], [100, 110, 120]))
    assert by['rpe']['p_vs_baseline'] < 0.05 and by['rpe']['p_vs_in_process'] is None
    stack = by['rpe (stack)']
    assert stack['p_vs_in_process'] == pytest.approx(welch([190, 240, 250], [200, 230, 260]))
    assert stack['p_vs_in_process'] > 0.5
    md = (tmp_path / 'out' / 'report.md').read_text()
    assert '| env | rpe | rpe (stack) | uniform |' in md
    assert f"| {stack['p_vs_baseline']:.3f} | {stack['p_vs_in_process']:.3f} |" in md
    with open(tmp_path / 'out' / 'report.csv') as fh:
        rows = {(r['buffer'], r['mode']): r for r in csv.DictReader(fh)}
    assert float(rows[('rpe', 'stack')]['p_vs_in_process']) == pytest.approx(
        stack['p_vs_in_process'])
    assert rows[('uniform', 'in-process')]['p_vs_baseline'] == ''
    # another baseline
    res = report.report([tmp_path / 'runs'], None, last_n=3, baseline='rpe')
    by = {r['label']: r for r in res['summary']}
    assert by['rpe']['p_vs_baseline'] is None and by['uniform']['p_vs_baseline'] < 0.05
