"""Reports from run directories: loading and grouping runs (runs), the paper's tables
and report.md/report.csv (tables), pre-registered families of tests (family), learning
curves (curves), and the interval estimates and tests they use (statistics)."""
from .curves import (SEED_TRACE, WINDOW, auto_window, curve, plot_curves, plot_env, raw_points,
                     shared_steps, smooth, window_label)
from .family import FAMILY_ALPHA, Comparison, family_tests, parse_comparison
from .runs import (IN_PROCESS, LAST_N, STACK, cut_at, find_runs, group_runs, label, load_run,
                   metric_steps, run_score)
from .statistics import (BOOTSTRAP_REPS, holm, iqm_ci95, mean_ci95, poi_ci95, t_ppf, welch,
                         welch_p)
from .tables import (BASELINE, CSV_COLUMNS, FAMILY_COLUMNS, family_markdown, markdown, report,
                     summarise, write_csv, write_family_csv)

__all__ = ['BASELINE', 'BOOTSTRAP_REPS', 'CSV_COLUMNS', 'Comparison', 'FAMILY_ALPHA',
           'FAMILY_COLUMNS', 'IN_PROCESS', 'LAST_N', 'SEED_TRACE', 'STACK', 'WINDOW',
           'auto_window', 'curve', 'cut_at', 'family_markdown', 'family_tests', 'find_runs',
           'group_runs', 'holm', 'iqm_ci95', 'label', 'load_run', 'markdown', 'mean_ci95',
           'metric_steps', 'parse_comparison', 'plot_curves', 'plot_env', 'poi_ci95',
           'raw_points', 'report', 'run_score', 'shared_steps', 'smooth', 'summarise',
           't_ppf', 'welch', 'welch_p', 'window_label', 'write_csv', 'write_family_csv']
