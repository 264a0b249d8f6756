"""The run-directory format shared by ``rpe-train`` and the ROS stack.

Layout of a run directory::

    RUN/
      config.yaml          fully resolved configuration (TrainConfig.to_dict() + extras)
      eval.csv             one row per evaluation (EVAL_COLUMNS)
      evaluations.npz      every evaluation episode, as Stable-Baselines3's EvalCallback
                           writes it: timesteps (n_evals,), results and ep_lengths
                           (n_evals, n_episodes); rewritten atomically after each evaluation
      train.csv            one row per logging interval (TRAIN_COLUMNS, + SAFETY_COLUMNS
                           for an env with a safety layer)
      tb/                  TensorBoard scalars (only when tensorboard is importable):
                           eval/* and train/* named as the CSV columns, and next to them
                           the tags Stable-Baselines3 users know (SB3_TRAIN_TAGS,
                           eval/mean_reward, eval/mean_ep_length)
      checkpoints/         step_<N>/ + `latest` (see rpe_core.training.checkpoint), N in env steps,
                           the last KEEP_CHECKPOINTS kept; the ROS stack's step_<N>/ holds
                           no buffer: its buffer is the replay node's snapshot,
                           checkpoints/replay.npz (REPLAY_FILE)
      summary.json         written at the end of a run
      bag/, bag-1/, ...    the ROS stack's bag parts, each with the recorder's
                           recorder_ledger.json (LEDGER_FILE)

A directory holds a run once it has an eval.csv or a checkpoints/ (``holds_run``); a new
run refuses such a directory (``check_new_run``), a run is continued with ``--resume``.

CSV files are append-safe: opening an existing run keeps its rows; ``truncate_after(step)``
(called on resume) drops rows past the resumed step so a resumed run never duplicates or
leaves stale rows; evaluations.npz is cut at the same step. Each row is flushed when written. Columns not known to the file's
header are ignored; missing values are written empty.
"""
from __future__ import annotations

import csv
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from ..disk import writing
from ..envs import SAFETY_COUNTERS

# eval_mode (rpe_core.envs.eval_mode): second_instance or training_env; older runs' files
# have no such column (read as a second instance).
EVAL_COLUMNS = ['step', 'return_mean', 'return_std', 'episodes', 'wall_time', 'updates',
                'return_min', 'return_max', 'eval_mode']
TRAIN_COLUMNS = ['step', 'updates', 'episodes', 'episode_return', 'episode_length',
                 'critic_loss', 'actor_loss',
                 'q_loss', 'q_mean', 'td_abs_mean', 'rpe_mean', 'reward_loss', 'state_loss',
                 'alpha', 'entropy', 'xi2', 'xi3', 'priority_mean', 'priority_max',
                 'buffer_size', 'updates_per_s', 'steps_per_s', 'wall_time']
# A run whose env has a safety layer (a ros: robot) adds its counters after these, each
# the total since the run began, summed over the sims (rpe_core.envs.SAFETY_COUNTERS).
SAFETY_COLUMNS = list(SAFETY_COUNTERS)


def train_columns(safety: bool = False) -> list[str]:
    """train.csv's header: TRAIN_COLUMNS, then SAFETY_COLUMNS where ``safety``."""
    return TRAIN_COLUMNS + (SAFETY_COLUMNS if safety else [])


def safety_totals(rows: list[dict]) -> dict[str, int]:
    """The safety counters of the last of ``rows`` (train.csv's), zeros where it has none:
    a resumed run's env starts its counters at 0 and the run counts on from these."""
    last = rows[-1] if rows else {}
    return {k: int(v) if isinstance(v, float) and math.isfinite(v) else 0
            for k, v in ((k, last.get(k)) for k in SAFETY_COLUMNS)}


# train.csv column -> the Stable-Baselines3 tag written next to ``train/<column>``. SB3's
# rollout/* average its last 100 episodes; these average the episodes that ended in the
# logging interval. The losses already carry SB3's names (train/critic_loss, ...).
SB3_TRAIN_TAGS = {'episode_return': 'rollout/ep_rew_mean',
                  'episode_length': 'rollout/ep_len_mean',
                  'steps_per_s': 'time/fps',
                  'updates': 'train/n_updates',
                  'alpha': 'train/ent_coef'}
# Columns whose values legitimately differ between two identical runs (timing).
TIMING_COLUMNS = ('wall_time', 'updates_per_s', 'steps_per_s')

from ..layout import CHECKPOINTS, CONFIG_FILE, LEDGER_FILE, REPLAY_FILE  # noqa: F401 (their home)
LOG_EVERY = 1000                       # env steps between train.csv rows
KEEP_CHECKPOINTS = 2                   # step_<N>/ directories kept


def _fmt(value):
    if value is None:
        return ''
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, str):
        return value
    try:
        f = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(f):
        return ''
    return repr(f)  # shortest round-trip representation: exact reproducibility on reload


class CsvLog:
    """An append-only CSV file with a fixed header."""

    def __init__(self, path: Path, columns: list[str]):
        self.path = Path(path)
        self.columns = list(columns)
        if self.path.exists() and self.path.stat().st_size > 0:
            with open(self.path, newline='') as fh:
                header = next(csv.reader(fh), None)
            if header:
                self.columns = header  # keep the file's header (older/newer column sets)
        else:
            with writing(self.path, 'nothing of it'), open(self.path, 'w', newline='') as fh:
                csv.writer(fh).writerow(self.columns)

    def append(self, row: dict) -> None:
        with writing(self.path, f'{self.path} up to its previous row'), \
                open(self.path, 'a', newline='') as fh:
            csv.writer(fh).writerow([_fmt(row.get(c)) for c in self.columns])
            fh.flush()

    def rows(self) -> list[dict]:
        return read_csv(self.path)

    def truncate_after(self, step: int) -> int:
        """Drop rows whose ``step`` > step; returns the number dropped. Atomic rewrite."""
        with open(self.path, newline='') as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = list(reader)
        if header is None:
            return 0
        i = header.index('step')
        keep = [r for r in rows if r and int(float(r[i])) <= step]
        dropped = len(rows) - len(keep)
        if dropped:
            tmp = self.path.with_suffix(self.path.suffix + '.tmp')
            with open(tmp, 'w', newline='') as fh:
                w = csv.writer(fh)
                w.writerow(header)
                w.writerows(keep)
            os.replace(tmp, self.path)
        return dropped


def read_csv(path) -> list[dict]:
    """Rows of a run CSV as dicts of floats (empty cells -> nan; non-numeric kept as str)."""
    out = []
    with open(path, newline='') as fh:
        for row in csv.DictReader(fh):
            conv = {}
            for k, v in row.items():
                if v is None or v == '':
                    conv[k] = float('nan')
                    continue
                try:
                    conv[k] = float(v)
                except ValueError:
                    conv[k] = v
            out.append(conv)
    return out


class _TensorBoard:
    def __init__(self, log_dir: Path, purge_step: int | None):
        self.writer = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except Exception:  # tensorboard not installed: logging is optional
            return
        try:
            self.writer = SummaryWriter(str(log_dir), purge_step=purge_step)
        except Exception:
            self.writer = None

    def scalars(self, prefix: str, row: dict, step: int, aliases: dict | None = None) -> None:
        """``prefix/key`` for each finite number in ``row``, and ``aliases[key]`` too."""
        if self.writer is None:
            return
        for k, v in row.items():
            if k == 'step' or v is None or isinstance(v, (str, bool)):
                continue
            try:
                f = float(v)
            except (TypeError, ValueError):
                continue
            if math.isfinite(f):
                self.writer.add_scalar(f'{prefix}/{k}', f, step)
                if aliases and k in aliases:
                    self.writer.add_scalar(aliases[k], f, step)

    def flush(self):
        if self.writer is not None:
            self.writer.flush()

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None


class RunDir:
    """A run directory (see the module docstring for the layout).

    ``resume_step``: when reopening a run to continue from a checkpoint at that step, rows
    past it are dropped from eval.csv/train.csv and TensorBoard events past it are purged.
    ``tensorboard``: None = on when importable; False = off.
    """

    CONFIG = CONFIG_FILE
    EVAL = 'eval.csv'
    EVALUATIONS = 'evaluations.npz'
    TRAIN = 'train.csv'
    SUMMARY = 'summary.json'

    def __init__(self, path, resume_step: int | None = None, tensorboard: bool | None = None,
                 eval_columns=None, train_columns=None):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.checkpoints_dir = self.path / CHECKPOINTS
        self.eval_log = CsvLog(self.path / self.EVAL, eval_columns or EVAL_COLUMNS)
        self.train_log = CsvLog(self.path / self.TRAIN, train_columns or TRAIN_COLUMNS)
        self._evals = read_evaluations(self.path)
        if resume_step is not None:
            self.eval_log.truncate_after(resume_step)
            self.train_log.truncate_after(resume_step)
            keep = self._evals['timesteps'] <= resume_step
            if not keep.all():
                self._evals = {k: v[keep] for k, v in self._evals.items()}
                self._write_evaluations()
        # the steps eval.csv holds: a resumed run may evaluate again at a step logged
        # after its checkpoint (at the checkpoint's own step), and one step, one row
        self._eval_steps = {int(r['step']) for r in self.eval_log.rows()
                            if isinstance(r.get('step'), float) and math.isfinite(r['step'])}
        self._tb = None
        if tensorboard is None or tensorboard:
            purge = resume_step + 1 if resume_step is not None else None
            self._tb = _TensorBoard(self.path / 'tb', purge)
        self._t0 = time.perf_counter()
        self._wall_offset = 0.0

    # --- wall clock (continues across resumes) ---
    def set_wall_offset(self, seconds: float) -> None:
        self._wall_offset = float(seconds)
        self._t0 = time.perf_counter()

    def wall_time(self) -> float:
        return self._wall_offset + (time.perf_counter() - self._t0)

    @property
    def tensorboard_enabled(self) -> bool:
        return self._tb is not None and self._tb.writer is not None

    # --- config ---
    def write_config(self, config: dict) -> None:
        tmp = self.path / (self.CONFIG + '.tmp')
        with writing(self.path / self.CONFIG, 'the previous config.yaml, if any'), \
                open(tmp, 'w') as fh:
            yaml.safe_dump(to_plain(config), fh, sort_keys=False, default_flow_style=False)
        os.replace(tmp, self.path / self.CONFIG)

    def read_config(self) -> dict:
        return read_config(self.path)

    # --- logs ---
    def log_eval(self, step: int, return_mean: float, return_std: float, episodes: int,
                 wall_time: float | None = None, episode_returns=None, episode_lengths=None,
                 **extra) -> dict:
        """One eval.csv row; with ``episode_returns`` (and ``episode_lengths``) also one
        evaluations.npz row holding every episode. A step eval.csv already holds (an
        evaluation made again after a resume) is not appended: returns None, with one
        line on stderr."""
        if int(step) in self._eval_steps:
            print(f'{self.path / self.EVAL}: step {int(step)} is evaluated already; '
                  f'the evaluation made again there (after a resume) is not appended',
                  file=sys.stderr)
            return None
        row = {'step': int(step), 'return_mean': float(return_mean),
               'return_std': float(return_std), 'episodes': int(episodes),
               'wall_time': self.wall_time() if wall_time is None else float(wall_time)}
        row.update(extra)
        if episode_returns is not None:
            self._append_evaluation(int(step), episode_returns, episode_lengths)
        self.eval_log.append(row)
        self._eval_steps.add(row['step'])
        if self._tb is not None:
            tb = {'return_mean': row['return_mean'], 'return_std': row['return_std']}
            sb3 = {'return_mean': 'eval/mean_reward'}
            if episode_lengths is not None and len(episode_lengths):
                tb['ep_length_mean'] = float(np.mean(episode_lengths))
                sb3['ep_length_mean'] = 'eval/mean_ep_length'
            self._tb.scalars('eval', tb, int(step), aliases=sb3)
            self._tb.flush()
        return row

    def _append_evaluation(self, step: int, returns, lengths) -> None:
        returns = np.asarray(returns, dtype=np.float64).ravel()
        lengths = (np.zeros(returns.size, dtype=np.int64) if lengths is None
                   else np.asarray(lengths, dtype=np.int64).ravel())
        ev = self._evals
        if lengths.size != returns.size:
            raise ValueError(f'{returns.size} episode returns but {lengths.size} lengths')
        if ev['timesteps'].size and ev['results'].shape[1] != returns.size:
            raise ValueError(f'{self.path / self.EVALUATIONS} holds {ev["results"].shape[1]} '
                             f'episodes per evaluation, got {returns.size}')
        self._evals = {'timesteps': np.append(ev['timesteps'], np.int64(step)),
                       'results': np.vstack([ev['results'].reshape(-1, returns.size),
                                             returns[None]]),
                       'ep_lengths': np.vstack([ev['ep_lengths'].reshape(-1, returns.size),
                                                lengths[None]])}
        self._write_evaluations()

    def _write_evaluations(self) -> None:
        tmp = self.path / (self.EVALUATIONS + '.tmp')
        with writing(self.path / self.EVALUATIONS, 'its previous rows'), open(tmp, 'wb') as fh:
            np.savez(fh, **self._evals)
        os.replace(tmp, self.path / self.EVALUATIONS)

    def evaluations(self) -> dict:
        """evaluations.npz as a dict of arrays (empty arrays when none was logged)."""
        return {k: v.copy() for k, v in self._evals.items()}

    def log_train(self, row: dict) -> dict:
        row = dict(row)
        row.setdefault('wall_time', self.wall_time())
        self.train_log.append(row)
        if self._tb is not None:
            self._tb.scalars('train', row, int(row['step']), aliases=SB3_TRAIN_TAGS)
        return row

    def eval_rows(self) -> list[dict]:
        return read_csv(self.path / self.EVAL)

    def train_rows(self) -> list[dict]:
        return read_csv(self.path / self.TRAIN)

    def write_summary(self, summary: dict) -> None:
        tmp = self.path / (self.SUMMARY + '.tmp')
        with writing(self.path / self.SUMMARY, 'the previous summary.json, if any'), \
                open(tmp, 'w') as fh:
            json.dump(summary, fh, indent=2, sort_keys=True, default=float)
        os.replace(tmp, self.path / self.SUMMARY)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def to_plain(obj):
    """Plain YAML/JSON types: dicts, lists, str, int, float, bool, None."""
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_plain(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj)
    if obj is None:
        return None
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def read_evaluations(path) -> dict:
    """``RUN/evaluations.npz`` as {timesteps (n,), results (n, k), ep_lengths (n, k)};
    empty arrays when the file does not exist. Read without pickle."""
    f = Path(path) / RunDir.EVALUATIONS
    if not f.exists():
        return {'timesteps': np.zeros(0, dtype=np.int64),
                'results': np.zeros((0, 0), dtype=np.float64),
                'ep_lengths': np.zeros((0, 0), dtype=np.int64)}
    with np.load(f, allow_pickle=False) as z:
        out = {k: np.asarray(z[k]) for k in ('timesteps', 'results', 'ep_lengths')}
    n = out['timesteps'].shape[0]
    if out['results'].shape[0] != n or out['ep_lengths'].shape != out['results'].shape:
        raise ValueError(f'{f}: inconsistent shapes {[v.shape for v in out.values()]}')
    return out


STACK_MODE = 'ros2-stack'   # ``mode`` of a stack run's config meta, checkpoints and summary


def is_stack_run(cfg: dict) -> bool:
    """Whether a run's config.yaml was written by ``train`` (the ROS stack): ``meta.mode``."""
    meta = cfg.get('meta') or {}
    return isinstance(meta, dict) and meta.get('mode') == STACK_MODE


def holds_run(path) -> bool:
    """Whether ``path`` holds a run already: an eval.csv or a checkpoints/ directory."""
    path = Path(path)
    return (path / RunDir.EVAL).exists() or (path / CHECKPOINTS).exists()


def check_new_run(path, advice: str | None = None) -> None:
    """FileExistsError when ``path`` holds a run: a new run never writes over one.
    ``advice``: what to do instead (default: --resume it or choose another --out)."""
    if holds_run(path):
        raise FileExistsError(f'{path} already holds a run; ' + (
            advice or f'use --resume {path} to continue it, or choose another --out'))


def read_config(path) -> dict:
    with open(Path(path) / RunDir.CONFIG) as fh:
        return yaml.safe_load(fh) or {}
