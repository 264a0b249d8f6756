"""``rpe-sweep``: the experiment grid (envs x algos x buffers x seeds) on Ray.

    rpe-sweep --envs HalfCheetah-v4 Hopper-v4 --algos td3 sac --buffers uniform per rpe \\
        --seeds 0-9 --steps 1000000 --out runs/grid [any other rpe-train flag]

Each (env, algo, buffer, seed) is one Ray task that runs ``rpe-train`` (or, with
``--stack``, ``ros2 run rpe_learner_node train``) as a child process with the same flags,
writing an ordinary run directory ``OUT/<env>/<algo>-<buffer>/seed_<k>/`` (its output goes
to ``sweep.log`` in that directory). Flags that rpe-sweep does not know are handed to
every run unchanged, e.g. ``--eval-every 5000 --set agent.hidden=[64,64]``.

``--seeds-per-task N`` trains up to N seeds of one (env, algo, buffer) in one process
(``rpe-train --seeds``: one batched update for all of them, TD3 with the buffers of
``SEED_BATCHED_BUFFERS``); each seed still writes its own run directory, and the task's
output goes to ``OUT/<env>/<algo>-<buffer>/sweep-seeds_<a>-<b>.log``. Only runs that start
from scratch are batched; a run resumed from its checkpoint continues alone.

Resuming is the normal way to run it: a run whose ``summary.json`` reports at least
``--steps`` steps is skipped; a run directory that holds a ``config.yaml`` but no finished
summary is continued with ``rpe-train --resume`` from its latest checkpoint; one that never
reached a checkpoint is moved to ``OUT/.partial/`` (kept for its logs) and starts over; a
run that fails is retried once (``--retries``), and the runs
that still fail are listed at the end and in ``OUT/sweep.json``, with their logs.

Ray: without ``--address`` a local Ray instance is started with ``--num-cpus`` CPUs (all
cores by default), bound to 127.0.0.1, without the dashboard and with usage statistics
off. ``--address HOST:PORT`` joins an existing cluster (``ray start --head`` on one
machine, ``ray start --address HOST:PORT`` on the others; see docs/sweeps.md); ``OUT`` must
then be a path every machine sees (a shared file system). Each task reserves
``--cpus-per-run`` CPUs (default 1), and its rpe-train gets as many torch threads
(``--threads``, unless it is passed through).

With ``--stack`` every task takes its own ROS_DOMAIN_ID (1..100), held by an exclusive
lock file in ``RPE_DOMAIN_LOCK_DIR`` (rpe_core.domains: the lock protocol the graph tests
and benches use too), so concurrent stacks on one machine never share a DDS domain, and records
its bag into ``RUN/bag`` (unless ``--no-record`` is passed through).

While it runs, a table of the grid (rows env algo/buffer, columns seeds) shows each run's
state: ``done`` (finished now), ``skip`` (finished before), ``NN%`` (running), ``wait``,
``retry``, ``FAIL``. At the end it calls rpe-report on ``OUT`` and writes the table with
95% CIs and the curve PNGs into ``OUT/report/`` (``--no-report`` skips that).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import sys
from pathlib import Path

from ..config import ALGORITHMS, BUFFERS
from ..sweeps import LOG, STATUS, grid, sweep
from ..training.seeds import parse_seeds
from ..usage import OneLineParser, UsageError

# Seeds batched in one task by default: bench/sweep_speed.py --per-process 1 2 4 8 measured
# 1.27x / 1.38x / 1.56x K = 1's seed-steps per CPU-second for K = 2 / 4 / 8 (TD3 + RPE-PER,
# HalfCheetah-v4); 4 takes most of the gain while a task still holds few runs until its
# slowest seed ends.
SEEDS_PER_TASK = 4
# rpe-train flags that the sweep sets itself for every run
OWN_FLAGS = ('--algo', '--buffer', '--env', '--seed', '--seeds', '--steps', '--out', '--resume',
             '--bag')


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(
        prog='rpe-sweep', description=__doc__.split('\n')[0], allow_abbrev=False,
        epilog='Any other flag is passed to every rpe-train run unchanged.')
    ap.add_argument('--envs', nargs='+', required=True, help='Gymnasium ids, e.g. Hopper-v4')
    ap.add_argument('--algos', nargs='+', choices=ALGORITHMS, default=['td3'])
    ap.add_argument('--buffers', nargs='+', choices=BUFFERS, required=True)
    ap.add_argument('--seeds', nargs='+', required=True, help='e.g. 0-9, or 0 1 2, or 0-4 7')
    ap.add_argument('--steps', type=int, required=True, help='environment steps per run')
    ap.add_argument('--out', required=True, help='the grid directory')
    ap.add_argument('--num-cpus', type=int, help='CPUs of the local Ray (default: all cores)')
    ap.add_argument('--address', help='join this Ray cluster (HOST:PORT) instead')
    ap.add_argument('--cpus-per-run', type=float, default=1.0,
                    help='CPUs each task reserves; its rpe-train gets as many torch threads')
    ap.add_argument('--seeds-per-task', type=int, default=SEEDS_PER_TASK, metavar='N',
                    help='train up to N new seeds of one group in one process (rpe-train '
                         '--seeds, one batched update; groups that cannot batch run one '
                         f'process per run); default {SEEDS_PER_TASK}; 1: one process per run')
    ap.add_argument('--retries', type=int, default=1, help='extra attempts per failed run')
    ap.add_argument('--stack', action='store_true',
                    help='run each task through the ROS stack (ros2 run rpe_learner_node train), '
                         'each on its own ROS_DOMAIN_ID')
    ap.add_argument('--no-report', action='store_true', help='do not call rpe-report at the end')
    ap.add_argument('--refresh', type=float, default=2.0, help='seconds between table redraws')
    return ap


def check_run_flags(args, extra: list[str]) -> bool:
    """Before any run starts: refuse (one line, True) a flag rpe-train does not take (with
    --stack the stack's own flags pass) or a bad config value; warn when --steps is all
    warm-up."""
    from .train import build_parser as train_parser
    from .train import config_from_args
    own = ['--env', args.envs[0], '--algo', args.algos[0], '--buffer', args.buffers[0],
           '--steps', str(args.steps), '--out', args.out]
    ap = train_parser()
    try:
        with contextlib.redirect_stderr(io.StringIO()):   # rpe-train's line: ours below
            flags = (ap.parse_known_args(extra + own)[0] if args.stack
                     else ap.parse_args(extra + own))
    except UsageError as exc:
        print(f'rpe-sweep: rpe-train does not accept {" ".join(extra)} '
              f'({exc.message.removeprefix("rpe-train: ")})', file=sys.stderr)
        return True
    try:
        config_from_args(flags, prog='rpe-sweep')
    except UsageError:
        return True
    return False


def main(argv=None) -> int:
    args, extra = build_parser().parse_known_args(argv)
    for flag in extra:
        if flag.split('=', 1)[0] in OWN_FLAGS:
            print(f'rpe-sweep: {flag.split("=", 1)[0]} is set per run by rpe-sweep; use '
                  f'--envs/--algos/--buffers/--seeds/--steps/--out', file=sys.stderr)
            return 2
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        print(f'rpe-sweep: {exc}', file=sys.stderr)
        return 2
    if args.steps < 1 or args.retries < 0 or args.cpus_per_run <= 0 \
            or args.seeds_per_task < 1 or (args.num_cpus is not None and args.num_cpus < 1):
        print('rpe-sweep: --steps, --seeds-per-task and --num-cpus must be >= 1, '
              '--retries >= 0, --cpus-per-run > 0', file=sys.stderr)
        return 2
    if check_run_flags(args, extra):
        return 2
    out = Path(args.out)
    runs = grid(args.envs, args.algos, args.buffers, seeds)
    # Ctrl-C or SIGTERM stop the grid cleanly (a background job ignores Ctrl-C: use kill):
    # Ray shuts down, the runs get SIGTERM, and the same command resumes them later.
    try:
        res = sweep(runs, out, args.steps, extra, stack=args.stack, address=args.address,
                    num_cpus=args.num_cpus, cpus_per_run=args.cpus_per_run,
                    seeds_per_task=args.seeds_per_task, retries=args.retries,
                    refresh=args.refresh)
    except KeyboardInterrupt:
        print(f'\nrpe-sweep: interrupted; run the same command again to resume the grid '
              f'(states in {out / STATUS})', file=sys.stderr)
        return 130
    for r in res['failures']:
        print(f'rpe-sweep: FAILED {r.group} seed {r.seed} '
              f'(rc {res["results"].get(r, {}).get("rc")}): see '
              f'{res["results"].get(r, {}).get("log", r.path(out) / LOG)}',
              file=sys.stderr)
    if not args.no_report:
        from ..reports import report
        try:
            rep = report([out], out / 'report')
        except FileNotFoundError as exc:
            print(f'rpe-sweep: no report: {exc}', file=sys.stderr)
        else:
            print(rep['markdown'])
            print(f'rpe-sweep: report in {out / "report"}')
    return 1 if res['failures'] else 0


if __name__ == '__main__':
    sys.exit(main())
