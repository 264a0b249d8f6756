"""The one description of a training stack: which nodes run, and with which parameters.

``ros2 run rpe_learner_node train`` (``stack.supervisor.Stack``) starts these nodes as child
processes; ``launch/train.launch.py`` turns the same list into launch_ros ``Node``
actions (``launch_nodes``), from launch arguments named as train's flags
(``env:=Hopper-v5 steps:=20000 out:=runs/x``). Parameters are named as the config keys
(``rpe_graph.params``); a parameter set to None is left at the node's own default.
"""
from __future__ import annotations

import contextlib
import difflib
import io
import math
import re
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import yaml
from rpe_core.training.run_dir import CHECKPOINTS, LEDGER_FILE, REPLAY_FILE, RunDir
from rpe_core.provenance import provenance
from rpe_core.training.rng import available_cores, default_threads
from rpe_core.transport import auth
from rpe_core.usage import UsageError
from rpe_graph import params

STATS_PERIOD = 0.5   # s between the nodes' statistics: the progress bar and the watchdog


@dataclass(frozen=True)
class NodeSpec:
    """One node of the stack: its name (also its log's), executable and parameters."""
    name: str
    package: str
    executable: str
    parameters: dict


def bag_part(bag: Path, k: int) -> Path:
    """The k-th bag part: OUT/bag, OUT/bag-1, ... (each recorder process writes one)."""
    return bag if k == 0 else bag.with_name(f'{bag.name}-{k}')


def recorder_parameters(bag: Path, run_id: str, chunk_size: int | None = None) -> dict:
    """The next bag part, continuing the last part's ledger so the sims resend exactly what
    is not yet on disk."""
    k = 0
    while bag_part(bag, k).exists():
        k += 1
    ledgers = [p for p in (bag_part(bag, j) / LEDGER_FILE for j in range(k)) if p.exists()]
    return {'output': str(bag_part(bag, k)), 'run_id': run_id,
            'ledger_file': str(ledgers[-1]) if ledgers else None, 'chunk_size': chunk_size}


def stack_nodes(config, args, out: Path, run_id: str, bag: Path | None,
                resume_steps: int | None = None, restarts: dict | None = None,
                spec=None) -> list[NodeSpec]:
    """The stack's nodes in start order: replay, recorder (when ``bag``), learner, sims.
    ``args``: train's parsed flags; ``restarts``: crashes so far per node (a restarted
    learner resumes from its checkpoint, a restarted sim takes a new seed); ``spec``: the
    env's EnvSpec, which sizes the replay (an env the replay's process cannot build)."""
    c, a, restarts = config, args, restarts or {}
    if a.sims < 1:
        raise ValueError('--sims must be >= 1')
    # The key's path (never the key): every node signs and checks with the run's key;
    # --no-key says so outright (NO_KEY), so no node falls back on $RPE_RUN_KEY_FILE.
    key = {'key_file': auth.NO_KEY if a.no_key else str(out / auth.KEY_FILE)}
    live = {'allow_param_changes': bool(a.allow_param_changes)}
    nodes = [NodeSpec('replay', 'rpe_replay_node', 'replay', {
        'env': c.env, 'buffer': c.buffer,
        'replay': yaml.safe_dump(c.strategy_options(), default_flow_style=True).strip(),
        'obs_dim': spec.obs_dim if spec else None, 'act_dim': spec.act_dim if spec else None,
        'buffer_size': c.buffer_size, 'seed': c.seed, 'run_id': run_id,
        # rpe-train learns once t >= start_steps and the buffer holds a batch.
        'start_steps': max(c.start_steps, c.agent.batch_size), 'stats_period': STATS_PERIOD,
        'updates_per_step': float(c.updates_per_step),
        'error_buffer': float(max(a.error_buffer, c.updates_per_step)),
        'snapshot_period': float(a.snapshot_period),
        'buffer_file': str(out / CHECKPOINTS / REPLAY_FILE),
        'rebuild_bag': str(bag) if bag is not None else None, **key})]
    if bag is not None:
        nodes.append(NodeSpec('recorder', 'rpe_replay_node', 'recorder',
                              {**recorder_parameters(bag, run_id,
                                                     getattr(args, 'bag_chunk_size', None)),
                               **key}))
    nodes.append(NodeSpec('learner', 'rpe_learner_node', 'learner', {
        'config': str(out / RunDir.CONFIG), 'out': str(out),
        'checkpoint_every': int(c.checkpoint_every),   # env steps, as in rpe-train
        'resume': resume_steps is not None or restarts.get('learner', 0) > 0,
        'requests_in_flight': a.requests_in_flight, 'policy_period': a.policy_period,
        # --threads unset: rpe-train's default (adaptive), over the cores the sims and the
        # replay leave free (each of them runs one thread: supervisor.child_environment)
        'threads': a.threads if a.threads is not None else default_threads(),
        'max_threads': max(1, available_cores() - a.sims - 1),
        'run_id': run_id, 'stats_period': STATS_PERIOD,
        'on_divergence': a.on_divergence,
        'debug_poison_update': a.debug_poison_update or None, **key, **live}))

    def split(n):
        return [n // a.sims + (1 if i < n % a.sims else 0) for i in range(a.sims)]
    per_sim, done_per_sim = split(c.steps), split(resume_steps or 0)
    for i in range(a.sims):
        name = 'sim' if a.sims == 1 else f'sim_{i}'
        nodes.append(NodeSpec(name, 'rpe_sim_node', 'sim', {
            'env': c.env, **params.env_option_values(c),
            'seed': c.seed + 1000 * i + 7919 * restarts.get(name, 0),
            'exploration_noise': c.agent.exploration_noise,
            'start_steps': math.ceil(c.start_steps / a.sims),
            'transitions_per_message': a.transitions_per_message,
            # Sim 0 evaluates (the paper's protocol on its own eval env).
            'eval_every': math.ceil(c.eval_every / a.sims) if i == 0 else 0,
            'eval_episodes': c.eval_episodes, 'steps': per_sim[i],
            'min_subscribers': 1 if bag is None else 2,
            'require_recorder': bag is not None, 'run_id': run_id,
            'initial_steps': done_per_sim[i], **key, **live}))
    return nodes


def default_namespace(out: Path) -> str:
    """/rpe/<run name>, with the name made a valid ROS name token."""
    token = re.sub(r'[^A-Za-z0-9_]', '_', out.resolve().name) or 'run'
    if token[0].isdigit():
        token = 'run_' + token
    return f'/rpe/{token}'


def check_namespace(ns: str) -> str:
    if not re.fullmatch(r'(/[A-Za-z_][A-Za-z0-9_]*)+', ns):
        raise ValueError(f'--namespace {ns!r} is not a valid ROS namespace (e.g. /rpe/run_1)')
    return ns


def run_identity(args, out: Path, previous: dict, resume: bool):
    """(namespace, run id, bag) of a run: a resumed run keeps its own (``previous``, its
    config.yaml's meta); a new one refuses a bag directory that exists."""
    namespace = check_namespace(args.namespace or previous.get('namespace')
                                or default_namespace(out))
    run_id = previous.get('run_id') or uuid.uuid4().hex[:16]
    bag = None
    if not args.no_record:
        bag = Path(args.bag) if args.bag else out / 'bag'
        if bag.exists() and not resume:
            raise ValueError(f'bag {bag} exists already; choose another --bag or --out')
    # only once the run is accepted: a refused one leaves nothing behind
    out.mkdir(parents=True, exist_ok=True)
    auth.make_key_file(out)   # the run's key: made once, kept by --resume
    return namespace, run_id, bag


# ------------------------------------------------------------------ the launch file's side

def launch_arguments(parser) -> dict:
    """{launch argument: help} of train's flags: ``--buffer-size`` is ``buffer_size``."""
    return {a.dest: a.help or '' for a in parser._actions
            if a.option_strings and a.dest != 'help'}


def argv_from_launch(configurations: dict, parser) -> list[str]:
    """train's argv for launch arguments (strings; '' = not given). A list flag takes a
    space-separated value (``hidden:='64 64'``, ``set:='a=1 b=2'``); a switch takes true or
    false."""
    import argparse
    known = launch_arguments(parser)
    unknown = sorted(set(configurations) - set(known))
    if unknown:
        close = difflib.get_close_matches(unknown[0], known, n=1)
        raise ValueError(f'unknown launch argument {unknown[0]}'
                         + (f' (did you mean {close[0]}?)' if close else ''))
    argv = []
    for action in parser._actions:
        value = str(configurations.get(action.dest, '')).strip()
        if action.dest not in known or value == '':
            continue
        flag = action.option_strings[-1] if isinstance(action, argparse.BooleanOptionalAction) \
            else action.option_strings[0]
        if action.nargs == 0 or isinstance(action, argparse.BooleanOptionalAction):
            on = yaml.safe_load(value)
            if not isinstance(on, bool):
                raise ValueError(f'launch argument {action.dest} must be true or false, '
                                 f'got {value!r}')
            if isinstance(action, argparse.BooleanOptionalAction):
                argv.append(action.option_strings[0] if on else flag)
            elif on:
                argv.append(flag)
        elif isinstance(action, argparse._AppendAction):
            for item in value.split():
                argv += [flag, item]
        elif action.nargs in ('+', '*') or isinstance(action.nargs, int):
            argv += [flag, *value.split()]
        else:
            argv += [flag, value]
    return argv


def launch_nodes(configurations: dict, probe_namespace: bool = True):
    """(namespace, nodes) of a launch: the launch arguments as train's flags, through
    train's parser and checks; writes OUT/config.yaml (the learner's ``config``) as train
    does. A new run only: ``train --resume`` continues one. ValueError (FileExistsError for
    an OUT that holds a run) names a problem in one line."""
    from rpe_core.envs import EVAL_SEED_OFFSET, env_options, get_env_spec
    from rpe_core.training.run_dir import STACK_MODE, check_new_run

    from rpe_core.cli.train import config_from_args

    from .args import build_stack_parser
    from .names import check_namespace_free
    parser = build_stack_parser()
    argv = argv_from_launch(configurations, parser)
    with contextlib.redirect_stderr(io.StringIO()) as said:
        try:
            args = parser.parse_args(argv)
            config, out, resume = config_from_args(args, prog='train.launch.py')
        except UsageError as exc:    # a mistake: launch's one-line error, not an exit
            raise ValueError(exc.message) from None
    sys.stderr.write(said.getvalue())   # a warning
    for flag in ('resume', 'offline_bag', 'seeds'):
        if getattr(args, flag):
            raise ValueError(f'launch argument {flag}: use ros2 run rpe_learner_node train')
    check_new_run(out)
    spec = get_env_spec(config.env, **env_options(config))
    namespace, run_id, bag = run_identity(args, out, {}, resume=False)
    nodes = stack_nodes(config, args, out, run_id, bag, spec=spec)
    if probe_namespace:
        check_namespace_free(namespace)
    resolved = config.to_dict()
    resolved['meta'] = {'mode': STACK_MODE, 'launch': True, 'env_spec': spec.to_dict(),
                        'eval_seed': config.seed + EVAL_SEED_OFFSET, 'namespace': namespace,
                        'run_id': run_id, 'bag': str(bag) if bag else None,
                        'provenance': provenance(
                            args.threads if args.threads is not None
                            else default_threads() or 'auto', None)}
    with RunDir(out, tensorboard=False) as run:
        run.write_config(resolved)
    return namespace, nodes


def sim_restarts_allowed(config) -> bool:
    """Whether a crashed sim may be restarted: always for a simulated env; for a ``ros:``
    robot as its YAML says (``RobotConfig.restart_allowed``: not in period mode unless
    ``safety.restart: true``)."""
    from rpe_core.envs import ROS_ENV_PREFIX
    if not config.env.startswith(ROS_ENV_PREFIX):
        return True
    from rpe_topic_env import load_robot_config
    return load_robot_config(config.env[len(ROS_ENV_PREFIX):],
                             dict(config.env_kwargs)).restart_allowed

