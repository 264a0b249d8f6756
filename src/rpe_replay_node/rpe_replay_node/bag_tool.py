"""``ros2 run rpe_replay_node bag_tool info|export|recover|play|load ...``

    bag_tool info BAG [--json]                       rosbag2-style summary + steps stored twice
    bag_tool export BAG OUT.hdf5|OUT.npz [--env-id E --obs-dim N --act-dim M]
                                                     D4RL keys: observations, actions,
                                                     rewards, next_observations, terminals,
                                                     timeouts
    bag_tool export BAG --format minari --dataset-id NAME
                                                     a Minari dataset in
                                                     $MINARI_DATASETS_PATH (minari.load_dataset)
      export writes actions in the env's own units (the bag holds them normalised to
      [-1, 1]; the bounds are the env's action space); --actions normalised keeps [-1, 1]
    bag_tool recover BAG [--out DIR | --in-place]    complete copy of a killed/truncated bag
    bag_tool play BAG [--rate R] [--topics T ...] [--loop]
                                                     republish the recorded CDR bytes
    bag_tool load BAG [--env-id ...]                 what load_transitions reads (a check)

The project's ``ros2 bag info|play`` (tools/ros2_lite) calls the same functions.
Exit status: 0 ok, 1 bad input (message on stderr), 2 usage.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

from rpe_core import bags


def play(bag, rate: float = 1.0, topics=None, loop: bool = False,
         wait_for_subscribers: float = 2.0, delay: float = 1.0, remap=None,
         node_name: str = 'rosbag2_player', log=print) -> int:
    """Publish a bag's messages (their recorded CDR bytes) with recorded timing / rate.

    Publishers use the recorded type and offered QoS (reliability, durability; depth at
    least 1000). Before the first message the player waits up to
    ``wait_for_subscribers`` s for every topic to have a subscriber, then ``delay`` s
    (DDS discovery would otherwise drop the first messages), and before exiting it waits for reliable
    subscribers to acknowledge everything. ``rate`` <= 0 plays as fast as possible.
    ``remap``: {recorded topic: topic to publish on} (``--remap FROM:=TO``).
    Returns the number of messages published.
    """
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from rpe_graph.messages import msg_class

    info = bags.bag_topics(bag)
    if topics:
        missing = [t for t in topics if t not in info]
        if missing:
            log(f'[play] topics not in the bag (ignored): {", ".join(missing)}')
        info = {t: v for t, v in info.items() if t in topics}
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init()
    node = rclpy.create_node(node_name)
    pubs = {}
    try:
        for topic, t in sorted(info.items()):
            try:
                cls = msg_class(t['type'])
            except Exception as exc:  # noqa: BLE001
                log(f'[play] skipping {topic}: cannot load type {t["type"]!r} ({exc})')
                continue
            offered = bags.qos_profiles(t['qos'])
            q = offered[0] if offered else {}
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST,
                             depth=max(1000, int(q.get('depth', 0) or 0)))
            qos.reliability = (ReliabilityPolicy.BEST_EFFORT if q.get('reliability') == 'best_effort'
                               else ReliabilityPolicy.RELIABLE)
            qos.durability = (DurabilityPolicy.TRANSIENT_LOCAL if q.get('durability') == 'transient_local'
                              else DurabilityPolicy.VOLATILE)
            pubs[topic] = node.create_publisher(cls, (remap or {}).get(topic, topic), qos)
        # topics recorded under an older definition play as this version's type (once per
        # topic: the per-message path stays a plain republish)
        older = {topic for topic in pubs
                 if not bags.schema_matches(info[topic]['type'], info[topic]['msgdef'])}
        if not pubs:
            log('[play] nothing to play')
            return 0
        deadline = time.monotonic() + wait_for_subscribers
        while time.monotonic() < deadline and any(p.get_subscription_count() == 0
                                                  for p in pubs.values()):
            time.sleep(0.02)
        # Matching is not symmetric: a subscriber may not have matched this publisher yet
        # when we see it (volatile topics would lose the first messages): wait ``delay``.
        time.sleep(max(0.0, delay))
        sent = 0
        while True:
            report = bags.LoadReport()
            t_bag0 = None
            t_wall0 = time.monotonic()
            for topic, _type, ts, data, _qos in bags.iter_messages(bag, set(pubs), report):
                if topic in older:
                    data = bags.current_cdr(info[topic]['type'], info[topic]['msgdef'], data)
                if t_bag0 is None:
                    t_bag0, t_wall0 = ts, time.monotonic()
                if rate > 0:
                    wait = t_wall0 + (ts - t_bag0) / 1e9 / rate - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                pubs[topic].publish(data)
                sent += 1
            for p in report.problems:
                log(f'[play] {p}')
            if not loop or not rclpy.ok():
                break
        for p in pubs.values():
            if p.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                p.wait_for_all_acked(Duration(seconds=10))
        log(f'[play] published {sent} messages on {len(pubs)} topic(s)')
        return sent
    finally:
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown()


def parse_remaps(items) -> dict:
    out = {}
    for item in items or []:
        if ':=' not in item:
            raise SystemExit(f'bad remap {item!r}: use FROM:=TO')
        a, b = item.split(':=', 1)
        out[a] = b
    return out


def _add_load_args(ap):
    ap.add_argument('--env-id')
    ap.add_argument('--obs-dim', type=int)
    ap.add_argument('--act-dim', type=int)


def _export(ap, args) -> int:
    if args.format == 'minari':
        if not args.dataset_id or args.out:
            ap.error('export --format minari takes --dataset-id NAME and no OUT file')
        try:
            rep, info = bags.export_minari(args.bag, args.dataset_id, args.obs_dim,
                                           args.act_dim, args.env_id, actions=args.actions)
        except ValueError as exc:       # BagError, or minari refusing the id
            print(f'error: {exc}', file=sys.stderr)
            return 1
        print(f"{info['dataset_id']} ({info['path']}): {info['episodes']} episodes "
              f"({info['unfinished']} unfinished, ended truncated), actions in "
              f"{args.actions} units; {rep.summary()}")
        return 0
    if not args.out or args.dataset_id:
        ap.error('export --format d4rl takes an OUT file (.hdf5, .h5 or .npz)')
    try:
        rep = bags.export_d4rl(args.bag, args.out, args.obs_dim, args.act_dim, args.env_id,
                               actions=args.actions)
    except ValueError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    print(f'{args.out}: actions in {args.actions} units; {rep.summary()}')
    if rep.loaded == 0:
        print('error: no transitions exported', file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    if argv is None:
        try:
            from rclpy.utilities import remove_ros_args
            argv = remove_ros_args(sys.argv)[1:]
        except Exception:  # noqa: BLE001
            argv = sys.argv[1:]
    ap = argparse.ArgumentParser(prog='bag_tool', description=__doc__.split('\n')[0])
    sub = ap.add_subparsers(dest='cmd', required=True)
    p = sub.add_parser('info', help='summary of a bag')
    p.add_argument('bag')
    p.add_argument('--json', action='store_true')
    p = sub.add_parser('export', help='transitions -> D4RL-style .hdf5 / .npz, or Minari')
    p.add_argument('bag')
    p.add_argument('out', nargs='?', help='.hdf5, .h5 or .npz file (format d4rl)')
    p.add_argument('--format', choices=('d4rl', 'minari'), default='d4rl')
    p.add_argument('--dataset-id', help='Minari dataset id, e.g. rpe/hopper-random-v0 '
                   '(format minari; written under $MINARI_DATASETS_PATH)')
    p.add_argument('--actions', choices=bags.ACTION_UNITS, default='env',
                   help="env: the env's own units (default; the bag holds actions "
                   'normalised to [-1, 1], scaled with the bounds of the env\'s action space); '
                   'normalised: the recorded [-1, 1] actions')
    _add_load_args(p)
    p = sub.add_parser('recover', help='complete copy of a killed/truncated bag')
    p.add_argument('bag')
    p.add_argument('--out')
    p.add_argument('--in-place', action='store_true')
    p = sub.add_parser('play', help='republish a bag')
    p.add_argument('bag')
    p.add_argument('--rate', '-r', type=float, default=1.0)
    p.add_argument('--topics', nargs='+')
    p.add_argument('--loop', '-l', action='store_true')
    p.add_argument('--wait-for-subscribers', type=float, default=2.0)
    p.add_argument('--remap', '-m', nargs='+', default=[], metavar='FROM:=TO')
    p.add_argument('--delay', '-d', type=float, default=1.0,
                   help='s to wait after the subscribers appeared, before the first message')
    p = sub.add_parser('load', help='check what load_transitions reads')
    p.add_argument('bag')
    _add_load_args(p)
    args = ap.parse_args(argv)
    try:
        if args.cmd == 'info':
            info = bags.bag_info(args.bag, duplicates=True)
            print(json.dumps(info, indent=1) if args.json else bags.format_info(info))
        elif args.cmd == 'export':
            return _export(ap, args)
        elif args.cmd == 'recover':
            res = bags.recover(args.bag, out=args.out, in_place=args.in_place)
            for prob in res['problems']:
                print(f'  ! {prob}')
            print(f"recovered {res['messages']} messages into {res['out']}: "
                  + ', '.join(f'{t}: {c}' for t, c in sorted(res['topics'].items())))
        elif args.cmd == 'play':
            play(args.bag, rate=args.rate, topics=args.topics, loop=args.loop,
                 wait_for_subscribers=args.wait_for_subscribers, delay=args.delay,
                 remap=parse_remaps(args.remap))
        elif args.cmd == 'load':
            data, pri, rep = bags.load_transitions(args.bag, args.obs_dim, args.act_dim,
                                                   args.env_id)
            print(rep.summary())
            print(f'env_id={rep.env_id} obs_dim={rep.obs_dim} act_dim={rep.act_dim} '
                  f'priorities={"none" if pri is None else rep.priorities_restored}')
    except bags.BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())
