"""Message types and QoS of rpe-ros bags: type names, the rosbags type store with our own
``rpe_interfaces`` definitions, rosbag2's RIHS01 type hashes, and offered-QoS YAML."""
from __future__ import annotations

import os
import pathlib

from .errors import BagError

TRANSITIONS = 'rpe_interfaces/msg/Transitions'
PRIORITY_UPDATE = 'rpe_interfaces/msg/PriorityUpdate'
REPLAY_STATS = 'rpe_interfaces/msg/ReplayStats'
MCAP_MAGIC = b'\x89MCAP0\r\n'
BAG_VERSION = 8            # rosbag2 metadata version of Jazzy
ROS_DISTRO = 'jazzy'


def find_msg_dir() -> pathlib.Path:
    """rpe_interfaces' .msg directory: the ament share dir, else the source tree."""
    for prefix in filter(None, os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)):
        cand = pathlib.Path(prefix) / 'share' / 'rpe_interfaces' / 'msg'
        if any(cand.glob('*.msg')):
            return cand
    roots = []
    if os.environ.get('RPE_ROS_ROOT'):
        roots.append(pathlib.Path(os.environ['RPE_ROS_ROOT']))
    roots.extend(pathlib.Path(__file__).resolve().parents)
    for root in roots:
        cand = root / 'src' / 'rpe_interfaces' / 'msg'
        if any(cand.glob('*.msg')):
            return cand
    raise BagError('cannot find rpe_interfaces/msg (no ament share dir, no source tree)')


_TYPESTORE = None


def typestore():
    """A ROS2_JAZZY rosbags typestore with every rpe_interfaces message registered."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        types = {}
        for path in sorted(find_msg_dir().glob('*.msg')):
            types.update(get_types_from_msg(path.read_text(), f'rpe_interfaces/msg/{path.stem}'))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def message_definition(msgtype: str) -> str:
    """The full ``ros2msg`` definition rosbag2 stores as the schema (dependencies included)."""
    text, _md5 = typestore().generate_msgdef(msgtype, ros_version=2)
    return text


def type_hash(msgtype: str) -> str:
    """rosbag2's ``topic_type_hash``: the RIHS01 hash of the type description.

    REP 2011: SHA-256 of the canonical JSON of the type description (the type and all
    referenced types, fields with type ids, capacities and nested type names, no default
    values or comments), as rosidl_generator_type_description computes it; rosbags
    implements the same algorithm. '' for a type this version does not know.
    """
    try:
        return typestore().hash_rihs01(msgtype)
    except Exception:  # noqa: BLE001 - type known only from a bag's schema
        return ''


def norm_def(text: str) -> str:
    """A message definition without comments/blank lines (to compare definitions)."""
    lines = []
    for line in text.split('\n'):
        if line.startswith('=' * 10):
            break
        line = line.split('#', 1)[0].strip()
        if line:
            lines.append(' '.join(line.split()))
    return '\n'.join(lines)


def schema_matches(msgtype: str, data: str) -> bool:
    """Whether a bag's schema for ``msgtype`` is this version's definition."""
    try:
        ours = message_definition(msgtype)
    except Exception:  # noqa: BLE001 - unknown type
        return False
    return norm_def(ours) == norm_def(data)


def qos_from_dict(d: dict):
    """A rosbags Qos from a plain dict (rclpy QoSProfile values, ints or names)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def enum(cls, value, default):
        if value is None:
            return default
        if isinstance(value, str):
            return cls[value.upper()]
        return cls(int(value))

    def tm(value):
        if value is None:
            return QosTime(0, 0)
        if isinstance(value, dict):
            return QosTime(int(value.get('sec', 0)), int(value.get('nsec', 0)))
        return QosTime(int(value[0]), int(value[1]))

    return Qos(enum(QosHistory, d.get('history'), QosHistory.KEEP_LAST), int(d.get('depth', 10)),
               enum(QosReliability, d.get('reliability'), QosReliability.RELIABLE),
               enum(QosDurability, d.get('durability'), QosDurability.VOLATILE),
               tm(d.get('deadline')), tm(d.get('lifespan')),
               enum(QosLiveliness, d.get('liveliness'), QosLiveliness.AUTOMATIC),
               tm(d.get('liveliness_lease_duration')),
               bool(d.get('avoid_ros_namespace_conventions', False)))


def dump_qos(qos) -> str:
    """offered_qos_profiles as rosbag2 v8 writes it (a YAML string) from Qos objects or dicts;
    a string is taken as that YAML already."""
    if isinstance(qos, str):
        return qos
    from rosbags.rosbag2.metadata import dump_qos_v8
    return dump_qos_v8([q if not isinstance(q, dict) else qos_from_dict(q) for q in qos])


def parse_qos_yaml(text: str) -> list[dict]:
    """offered_qos_profiles (v8 YAML string) -> list of dicts (safe YAML, never code)."""
    if not text:
        return []
    from ruamel.yaml import YAML
    try:
        data = YAML(typ='safe').load(text)
    except Exception:  # noqa: BLE001
        return []
    return [d for d in data if isinstance(d, dict)] if isinstance(data, list) else []
