"""rpe-report: per-seed metric, mean and 95% CI across seeds, files written."""
from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from rpe_core import reports
from rpe_core.cli import report as report_cli
from rpe_core.training.run_dir import RunDir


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
        assert reports.t_ppf(0.975, df) == pytest.approx(ref, abs=1e-4)
    assert reports.t_ppf(0.025, 3) == pytest.approx(-reports.t_ppf(0.975, 3))


def test_two_seeds_mean_and_ci(tmp_path, capsys):
    # seed 0: two early evaluations at 0 then ten at 100 -> last-10 mean 100
    # seed 1: two early evaluations at 1000 then ten at 200 -> last-10 mean 200
    _fake_run(tmp_path / 'runs' / 's0', 'Hopper-v5', 'td3', 'rpe', 0, [0, 0] + [100] * 10)
    _fake_run(tmp_path / 'runs' / 's1', 'Hopper-v5', 'td3', 'rpe', 1, [1000, 1000] + [200] * 10)
    # a single-seed group: CI n/a; its last-10 mean is mean(3..12) = 7.5
    _fake_run(tmp_path / 'runs' / 'u0', 'Hopper-v5', 'td3', 'uniform', 0, list(range(1, 13)))
    out = tmp_path / 'out'
    assert report_cli.main([str(tmp_path / 'runs'), '--out', str(out)]) == 0
    printed = capsys.readouterr()
    res = reports.report([tmp_path / 'runs'], None)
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
    sm = reports.smooth(v, 10)
    # ends: the window shrinks to the distance from the nearer end -> raw first/last points
    assert sm[0] == 1.0 and sm[-1] == 12.0
    assert sm[1] == pytest.approx(2.0)          # mean(1, 2, 3)
    assert sm[-2] == pytest.approx(11.0)        # mean(10, 11, 12)
    # interior: the full window, evaluations i-4 .. i+5 (10 points)
    assert sm[5] == pytest.approx(np.mean(v[1:11]))
    # a linear curve stays linear under a symmetric window (no lag, no drag)
    lin = np.linspace(0, 1000, 40)
    sl = reports.smooth(lin, 9)
    np.testing.assert_allclose(sl, lin)
    assert reports.smooth(v, 1).tolist() == v.tolist()
    # the paper's window for a 1M-step run evaluated every 10k (101 evaluations), less
    # for shorter curves, never below 1
    assert reports.auto_window(101) == 10 and reports.auto_window(1000) == 10
    assert reports.auto_window(21) == 2 and reports.auto_window(6) == 1
    assert reports.auto_window(0) == 1


def test_curve_band_at_shared_steps():
    runs = [{'steps': np.array([1., 2., 3.]), 'returns': np.array([0., 0., 0.])},
            {'steps': np.array([1., 2., 3., 4.]), 'returns': np.array([2., 2., 2., 9.])}]
    steps, mean, std = reports.curve(runs, 10)
    assert steps.tolist() == [1, 2, 3]           # steps all seeds share
    assert mean.tolist() == [1, 1, 1] and std.tolist() == [1, 1, 1]
    ps, pm = reports.raw_points(runs)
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
    groups = reports.group_runs([reports.load_run(tmp_path / 'r')])
    fig, ax = plt.subplots()
    reports.plot_env(ax, groups, 'HalfCheetah-v4', window)
    smoothed, points = ax.lines[0], ax.lines[1]
    traces = [ln for ln in ax.lines if ln.get_gid() == reports.SEED_TRACE]
    assert len(traces) == 1 and traces[0].get_ydata().tolist() == returns
    assert traces[0].get_zorder() < smoothed.get_zorder()       # under the mean
    assert smoothed.get_xdata()[-1] == 60000 and smoothed.get_ydata()[-1] == 3496.0
    assert points.get_ydata().tolist() == returns         # the raw points are drawn
    label = ax.get_legend().get_texts()[0].get_text()
    w = 1 if window is None else 10
    assert label.endswith(f'; {reports.window_label(w)})')
    assert ('raw, no smoothing' in label) == (window is None)
    assert ('centred mean of 10 evals' in label) == (window == 10)
    # within the smoothing it states: each plotted value is the stated window's mean
    np.testing.assert_allclose(smoothed.get_ydata(), reports.smooth(np.array(returns), w))
    plt.close(fig)


def test_at_step_cuts_every_run(tmp_path):
    _fake_run(tmp_path / 'a', 'Hopper-v4', 'td3', 'rpe', 0, [1, 2, 3, 4, 100, 100])
    res = reports.report([tmp_path], None, last_n=2, at_step=4000)
    row = res['summary'][0]
    assert row['last_step'] == 4000 and row['scores'] == [3.5]
    assert 'at or before step 4000' in res['markdown']


def test_no_runs_is_an_error(tmp_path):
    assert report_cli.main([str(tmp_path)]) == 2


def test_stack_runs_are_their_own_group_and_welch_tests_compare_groups(tmp_path):
    from scipy.stats import ttest_ind

    scores = {('uniform', False): [100, 110, 120], ('rpe', False): [200, 230, 260],
              ('rpe', True): [190, 240, 250]}
    for (buf, stack), values in scores.items():
        for seed, v in enumerate(values):
            name = f"{buf}{'-stack' if stack else ''}-{seed}"
            _fake_run(tmp_path / 'runs' / name, 'Hopper-v4', 'td3', buf, seed, [v] * 3,
                      stack=stack)
    res = reports.report([tmp_path / 'runs'], tmp_path / 'out', last_n=3, plots=False)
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
    res = reports.report([tmp_path / 'runs'], None, last_n=3, baseline='rpe')
    by = {r['label']: r for r in res['summary']}
    assert by['rpe']['p_vs_baseline'] is None and by['uniform']['p_vs_baseline'] < 0.05


# --- the rliable statistics, the paper's metric against the baseline, seed traces -------

def test_iqm_of_known_arrays():
    from rpe_core.reports import statistics as st
    # n = 8: int(0.25 * 8) = 2 cut from each end of the sorted values -> mean(3, 4, 5, 6)
    assert st.iqm([8, 1, 7, 2, 6, 3, 5, 4]) == pytest.approx(4.5)
    # an outlier does not move it: mean of the middle 4 of 8
    assert st.iqm([1, 2, 3, 4, 5, 6, 7, 1e9]) == pytest.approx(4.5)
    # n = 10: 2 cut each end -> mean of the 6 middle values
    assert st.iqm(np.arange(10.0)) == pytest.approx(np.mean([2, 3, 4, 5, 6, 7]))
    # n = 3: int(0.75) = 0 cut -> the mean
    assert st.iqm([1, 2, 9]) == pytest.approx(4.0)


def test_probability_of_improvement_is_mann_whitney_u_over_nm():
    from scipy.stats import mannwhitneyu
    from rpe_core.reports import statistics as st
    x, y = [3, 5, 5, 8], [1, 5, 7]
    # pairs (x > y) by hand: 3>1; 5>1 twice; 8>1, 8>5, 8>7 -> 6 wins; 5=5 twice -> 2 ties
    assert st.probability_of_improvement(x, y) == pytest.approx((6 + 0.5 * 2) / 12)
    u = mannwhitneyu(x, y, alternative='two-sided').statistic
    assert st.probability_of_improvement(x, y) == pytest.approx(u / 12)
    assert st.probability_of_improvement(y, x) == pytest.approx(1 - (6 + 1) / 12)
    assert st.probability_of_improvement([1, 2], [3, 4]) == 0.0
    assert st.probability_of_improvement([2, 2], [2]) == 0.5


def test_bootstrap_intervals_contain_the_point_shrink_with_n_and_are_seeded():
    from rpe_core.reports import statistics as st
    rng = np.random.default_rng(1)
    widths = []
    for n in (5, 20, 80):
        x = rng.normal(100.0, 10.0, n)
        point, lo, hi = st.iqm_ci95(x)
        assert lo <= point <= hi
        assert st.iqm_ci95(x) == (point, lo, hi)          # fixed seed: reproducible
        widths.append(hi - lo)
    # the width falls about as 1/sqrt(n): each step quarters n
    assert widths[0] > 1.4 * widths[1] > 1.4 ** 2 * widths[2]
    a, b = rng.normal(1.0, 1.0, 10), rng.normal(0.0, 1.0, 10)
    point, lo, hi = st.poi_ci95(a, b)
    assert point == pytest.approx(st.probability_of_improvement(a, b))
    assert 0.0 <= lo <= point <= hi <= 1.0
    a4, b4 = np.repeat(a, 4), np.repeat(b, 4)            # same P, 4x the runs
    p4, lo4, hi4 = st.poi_ci95(a4, b4)
    assert p4 == pytest.approx(point) and hi4 - lo4 < 0.7 * (hi - lo)
    assert st.iqm_ci95([5.0]) == (5.0, None, None)
    assert st.poi_ci95([1.0], [0.0, 2.0]) == (0.5, None, None)


def test_stratified_bootstrap_resamples_within_each_task():
    from rpe_core.reports import statistics as st
    # two tasks on different scales: a resample that mixed tasks would put task B's
    # values (1000s) into task A's rows; within-task resampling keeps every row's
    # per-task mean inside that task's range
    task_a, task_b = np.array([1.0, 2.0, 3.0]), np.array([1000.0, 2000.0, 3000.0])
    seen = []

    def stat(draws):
        a, b = draws
        seen.append((a.min(), a.max(), b.min(), b.max(), a.shape, b.shape))
        return a.mean(axis=1) + b.mean(axis=1)
    lo, hi = st.stratified_bootstrap_ci(stat, [[task_a, task_b]], reps=500, seed=3)
    amin, amax, bmin, bmax, sa, sb = seen[0]
    assert (amin, amax, bmin, bmax) == (1.0, 3.0, 1000.0, 3000.0)
    assert sa == sb == (500, 3)
    assert 1000 + 1 <= lo <= 2002 <= hi <= 3000 + 3
    # P over two tasks is the mean of the per-task P
    p, _, _ = st.poi_ci95([[2.0, 3.0], [0.0, 0.0]], [[1.0, 1.0], [5.0, 5.0]], reps=200)
    assert p == pytest.approx(0.5)


def test_welch_difference_ci_and_hedges_g_by_hand():
    from scipy.stats import ttest_ind
    from rpe_core.reports import statistics as st
    x, y = [4.0, 5.0, 6.0], [1.0, 2.0, 3.0]
    w = st.welch(x, y)
    # equal variances 1, n = m = 3: se = sqrt(1/3 + 1/3), df = 4 (Welch-Satterthwaite)
    se = math.sqrt(2 / 3)
    assert w.diff == pytest.approx(3.0) and w.df == pytest.approx(4.0)
    assert w.diff_lo == pytest.approx(3.0 - 2.7764 * se, abs=1e-3)
    assert w.diff_hi == pytest.approx(3.0 + 2.7764 * se, abs=1e-3)
    assert w.p == pytest.approx(ttest_ind(x, y, equal_var=False).pvalue)
    # pooled std 1 -> d = 3; J(4) = Gamma(2) / (sqrt(2) Gamma(1.5)) = 0.79788
    assert w.hedges_g == pytest.approx(3.0 * 0.79788, abs=1e-4)
    assert st.hedges_g(y, x) == pytest.approx(-w.hedges_g)
    # unequal variances and sizes: the CI is scipy's Welch interval
    a, b = [10.0, 14.0, 9.0, 20.0, 13.0], [7.0, 8.0, 8.5]
    w = st.welch(a, b)
    ci = ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert (w.diff_lo, w.diff_hi) == pytest.approx((ci.low, ci.high))
    assert st.welch([1.0], [2.0, 3.0]).p is None


def _fake_grid(root, env, algo, scores_by_buffer, n_evals=21, eval_every=10000):
    """rpe-sweep's layout: GRID/<env>/<algo>-<buffer>/seed_<k>/; each run's evaluations
    at 0, 10k, ..., a ramp of 11 values then 10 at its final score."""
    for buf, scores in scores_by_buffer.items():
        for seed, score in enumerate(scores):
            rd = RunDir(root / env / f'{algo}-{buf}' / f'seed_{seed}', tensorboard=False)
            rd.write_config({'algo': algo, 'buffer': buf, 'env': env, 'seed': seed})
            ramp = [-500.0 + 50 * i for i in range(n_evals - 10)]
            for i, r in enumerate(ramp + [float(score)] * 10):
                rd.log_eval(step=i * eval_every, return_mean=r, return_std=1.0, episodes=10,
                            wall_time=float(i))
            rd.close()


def test_the_plans_quantities_on_a_sweep_grid(tmp_path):
    from scipy.stats import ttest_ind
    from rpe_core.reports import statistics as st
    uni = [3000.0, 3500.0, 4000.0, 4200.0, 5000.0]
    rpe = [3600.0, 4100.0, 4400.0, 5200.0, 6100.0]
    _fake_grid(tmp_path / 'grid', 'HalfCheetah-v4', 'td3', {'uniform': uni, 'rpe': rpe})
    out = tmp_path / 'out'
    assert report_cli.main([str(tmp_path / 'grid'), '--out', str(out), '--last', '10',
                        '--no-plots']) == 0
    res = reports.report([tmp_path / 'grid'], None, last_n=10)
    by = {r['buffer']: r for r in res['summary']}
    r, u = by['rpe'], by['uniform']
    # the paper's metric: the mean of the evaluations at 110k..200k = the final score
    assert r['scores'] == rpe and u['scores'] == uni
    assert (r['metric_from'], r['metric_to']) == (110000, 200000)
    assert r['mean'] == pytest.approx(np.mean(rpe))
    # n = 5: int(1.25) = 1 cut each end -> mean of the middle three
    assert r['iqm'] == pytest.approx(np.mean([4100, 4400, 5200]))
    assert r['iqm_lo'] <= r['iqm'] <= r['iqm_hi']
    assert r['p_vs_baseline'] == pytest.approx(ttest_ind(rpe, uni, equal_var=False).pvalue)
    assert r['diff'] == pytest.approx(np.mean(rpe) - np.mean(uni))
    ci = ttest_ind(rpe, uni, equal_var=False).confidence_interval(0.95)
    assert (r['diff_lo'], r['diff_hi']) == pytest.approx((ci.low, ci.high))
    assert r['hedges_g'] == pytest.approx(st.hedges_g(rpe, uni)) and r['hedges_g'] > 0
    # P(rpe > uniform): count the 25 pairs by hand: 3600 beats 3000 and 3500 (2);
    # 4100: 3 ; 4400: 4 ; 5200: 5 ; 6100: 5 -> 19 / 25
    assert r['poi'] == pytest.approx(19 / 25)
    assert r['poi_lo'] <= r['poi'] <= r['poi_hi']
    for key in ('diff', 'p_vs_baseline', 'hedges_g', 'poi'):
        assert u[key] is None                          # the baseline is not tested on itself
    md = (out / 'report.md').read_text()
    assert '## Against uniform' in md and '110000-200000' in md
    assert f"{r['diff']:.1f} [{r['diff_lo']:.1f}, {r['diff_hi']:.1f}]" in md
    assert f"{r['poi']:.2f} [{r['poi_lo']:.2f}, {r['poi_hi']:.2f}]" in md
    assert f"{r['iqm']:.1f} [{r['iqm_lo']:.1f}, {r['iqm_hi']:.1f}]" in md
    with open(out / 'report.csv') as fh:
        rows = {row['buffer']: row for row in csv.DictReader(fh)}
    assert float(rows['rpe']['poi']) == pytest.approx(19 / 25)
    assert float(rows['rpe']['hedges_g']) == pytest.approx(r['hedges_g'])
    assert float(rows['rpe']['iqm']) == pytest.approx(r['iqm'])
    assert rows['uniform']['diff'] == '' and rows['uniform']['poi'] == ''
    # the same seed gives the same intervals; another resample count other ones
    again = reports.report([tmp_path / 'grid'], None, last_n=10)
    assert {k: again['summary'][0][k] for k in ('iqm_lo', 'poi_lo')} == \
        {k: res['summary'][0][k] for k in ('iqm_lo', 'poi_lo')}
    assert report_cli.main([str(tmp_path / 'grid'), '--bootstrap-reps', '0']) == 2


def test_curve_png_draws_every_seeds_trace(tmp_path):
    matplotlib = pytest.importorskip('matplotlib')
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    _fake_grid(tmp_path, 'Hopper-v4', 'td3', {'uniform': [100, 200, 300], 'rpe': [150, 250]})
    groups = reports.group_runs([reports.load_run(p) for p in reports.find_runs([tmp_path])])
    fig, ax = plt.subplots()
    reports.plot_env(ax, groups, 'Hopper-v4')
    traces = [ln for ln in ax.lines if ln.get_gid() == reports.SEED_TRACE]
    assert len(traces) == 5
    assert sorted(t.get_ydata()[-1] for t in traces) == [100, 150, 200, 250, 300]
    means = [ln for ln in ax.lines if ln.get_label().startswith('TD3 ')]
    assert len(means) == 2
    for t in traces:                               # same colour as its group, thinner
        assert t.get_color() in {m.get_color() for m in means}
        assert t.get_linewidth() < means[0].get_linewidth()
    plt.close(fig)


def test_holm_adjusted_p_by_hand():
    from rpe_core.reports import statistics as st
    # sorted: 0.005 x 4 = 0.02, 0.01 x 3 = 0.03, 0.03 x 2 = 0.06, 0.04 x 1 = 0.04 -> 0.06
    # (never below the one before), given back in the input order
    assert st.holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert st.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])            # capped at 1
    assert st.holm([0.02]) == pytest.approx([0.02])                    # a family of one
    assert st.holm([]) == []


def test_comparisons_parse_and_bad_ones_are_refused():
    c = reports.parse_comparison('HalfCheetah-v4/td3/rpe:emcn_uniform')
    assert c == reports.Comparison('HalfCheetah-v4', 'td3', 'rpe', 'emcn_uniform', None)
    c = reports.parse_comparison('ALE/Pong-v5/sac/rpe:uniform@300000')
    assert (c.env, c.algo, c.at_step) == ('ALE/Pong-v5', 'sac', 300000)
    for bad in ('rpe:uniform', 'Hopper-v4/td3/rpe', 'Hopper-v4/td3/rpe:uniform@x',
                'Hopper-v4//rpe:uniform'):
        with pytest.raises(ValueError, match='ENV/ALGO/BUFFER:BUFFER'):
            reports.parse_comparison(bad)
    assert report_cli.main(['.', '--family', 'Hopper-v4/td3/rpe']) == 2


def test_a_holm_family_of_the_plans_secondary_comparisons(tmp_path):
    from scipy.stats import ttest_ind
    from rpe_core.reports import statistics as st
    uni = [3000.0, 3500.0, 4000.0, 4200.0, 5000.0]
    emcn = [3100.0, 3600.0, 3900.0, 4600.0, 5200.0]
    rpe = [4600.0, 5100.0, 5400.0, 6200.0, 7100.0]
    _fake_grid(tmp_path / 'grid', 'HalfCheetah-v4', 'td3',
               {'uniform': uni, 'emcn_uniform': emcn, 'rpe': rpe})
    family = ['HalfCheetah-v4/td3/emcn_uniform:uniform', 'HalfCheetah-v4/td3/rpe:emcn_uniform',
              'Hopper-v4/td3/rpe:uniform',                # not run: no Hopper runs
              'HalfCheetah-v4/td3/rpe:uniform@100000']   # cut: evaluations at 10k..100k
    out = tmp_path / 'out'
    assert report_cli.main([str(tmp_path / 'grid'), '--out', str(out), '--no-plots',
                        '--family', *family]) == 0
    res = reports.report([tmp_path / 'grid'], None,
                        family=[reports.parse_comparison(c) for c in family])
    a1, a2, hopper, cut = res['family']
    p1 = ttest_ind(emcn, uni, equal_var=False).pvalue
    p2 = ttest_ind(rpe, emcn, equal_var=False).pvalue
    assert a1['p'] == pytest.approx(p1) and a2['p'] == pytest.approx(p2)
    assert a2['diff'] == pytest.approx(np.mean(rpe) - np.mean(emcn))
    assert hopper['p'] is None and hopper['p_holm'] is None and hopper['rejected'] is None
    # cut at 100k, the last 10 evaluations are 10k..100k: the ramp -450..0, the same
    # in every run -> no difference and no p (both sides constant); not run either
    assert cut['steps'] == [(10000, 100000)] and cut['diff'] == pytest.approx(0.0)
    assert cut['p'] is None and cut['rejected'] is None
    # the family is the two comparisons that ran
    holm = st.holm([p1, p2])
    assert (a1['p_holm'], a2['p_holm']) == pytest.approx(tuple(holm))
    assert a1['rejected'] is (holm[0] <= 0.05) and a2['rejected'] is (holm[1] <= 0.05)
    assert a2['rejected'] and not a1['rejected']
    md = (out / 'report.md').read_text()
    assert '## Holm-Bonferroni family' in md and '2 of 4 comparisons could be run' in md
    assert f"| HalfCheetah-v4 td3: rpe vs emcn_uniform | 110000-200000 | 5 / 5 |" in md
    assert '| Hopper-v4 td3: rpe vs uniform | n/a | 0 / 0 |' in md
    with open(out / 'family.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert [r['buffer'] for r in rows] == ['emcn_uniform', 'rpe', 'rpe', 'rpe']
    assert float(rows[1]['p_holm']) == pytest.approx(holm[1]) and rows[1]['rejected'] == 'True'
    assert rows[2]['p'] == '' and rows[3]['at_step'] == '100000'
    # a cut that no run has reached (runs not yet extended to 300k): not run, no seeds
    res = reports.report([tmp_path / 'grid'], None,
                        family=[reports.parse_comparison('HalfCheetah-v4/td3/rpe:uniform@300000')])
    assert res['family'][0]['n'] == 0 and res['family'][0]['rejected'] is None


def test_a_repeated_evaluation_step_keeps_its_last_row_with_one_warning(tmp_path, capsys):
    """An eval.csv of an older resumed run holds a step twice: the report keeps the last
    row of that step, says so once, and plots and scores the run."""
    for seed in (0, 1):
        _fake_run(tmp_path / 'runs' / f's{seed}', 'Hopper-v5', 'td3', 'rpe', seed,
                  [10.0 * seed + i for i in range(12)])
    path = tmp_path / 'runs' / 's0' / 'eval.csv'
    lines = path.read_text().splitlines()             # header, then steps 1000, 2000, ...
    assert lines[12].startswith('12000,11.0,')
    lines.append('12000,99.0,1.0,10,11.5,,,,')       # made again after a resume
    path.write_text('\n'.join(lines) + '\n')
    assert report_cli.main([str(tmp_path / 'runs'), '--out', str(tmp_path / 'out')]) == 0
    err = capsys.readouterr().err
    warnings = [line for line in err.splitlines() if 'repeat a step' in line]
    assert len(warnings) == 1 and str(path) in warnings[0], err
    by_seed = {r['seed']: r for r in (reports.load_run(tmp_path / 'runs' / f's{s}')
                                      for s in (0, 1))}
    assert by_seed[0]['steps'].tolist() == [1000.0 * (i + 1) for i in range(12)]
    assert by_seed[0]['returns'][-1] == 99.0
    assert (tmp_path / 'out' / 'curves_Hopper-v5.png').is_file()
