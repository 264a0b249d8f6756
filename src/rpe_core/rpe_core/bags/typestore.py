"""Message types and QoS of rpe-ros bags: type names, the rosbags type store with our own
``rpe_interfaces`` definitions, rosbag2's RIHS01 type hashes, and offered QoS profiles."""
from __future__ import annotations

import os
import pathlib

from .errors import BagError

TRANSITIONS = 'rpe_interfaces/msg/Transitions'
PRIORITY_UPDATE = 'rpe_interfaces/msg/PriorityUpdate'
REPLAY_STATS = 'rpe_interfaces/msg/ReplayStats'
MCAP_MAGIC = b'\x89MCAP0\r\n'
BAG_VERSION = 9            # what rosbag2 Jazzy writes (rosbag2_storage/bag_metadata.hpp)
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


# The vectorised Transitions decoder (decode.py) reads the fields up to ``truncated``; a
# bag recorded before later fields were added (run_id, seq, ..., the MAC) reads the same.
DECODED_UP_TO = {TRANSITIONS: 'truncated'}


def _fields(msgtype: str, text: str) -> list:
    from rosbags.typesys import get_types_from_msg
    return [(name, repr(desc)) for name, desc in get_types_from_msg(text, msgtype)[msgtype][1]]


def schema_readable(msgtype: str, data: str) -> bool:
    """Whether the loader reads a bag's ``msgtype`` messages: this version's definition, or
    one that agrees with it on every field the decoder reads (``DECODED_UP_TO``)."""
    if schema_matches(msgtype, data):
        return True
    last = DECODED_UP_TO.get(msgtype)
    if last is None:
        return False
    try:
        ours, theirs = _fields(msgtype, message_definition(msgtype)), _fields(msgtype, data)
    except Exception:  # noqa: BLE001 - an unparsable schema is not readable
        return False
    k = [name for name, _ in ours].index(last) + 1
    return theirs[:k] == ours[:k]


_BAG_STORES: dict = {}


def bag_typestore(msgtype: str, data: str):
    """A typestore that reads ``msgtype`` as the bag's own schema ``data`` defines it (an
    older definition of one of our messages), this version's store when they agree."""
    if schema_matches(msgtype, data):
        return typestore()
    key = (msgtype, data)
    if key not in _BAG_STORES:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore
        store = get_typestore(Stores.ROS2_JAZZY)
        store.register(get_types_from_msg(data, msgtype))
        _BAG_STORES[key] = store
    return _BAG_STORES[key]


# ----------------------------------------------------------------------------- QoS
# offered_qos_profiles as rosbag2 Jazzy writes them (metadata version 9), from the rosbag2
# source (jazzy branch):
# - rosbag2_storage/src/rosbag2_storage/qos.cpp, convert<rclcpp::QoS>::encode: one map per
#   publisher, keys in the order of QOS_KEYS; from version 9 the four policies are rmw's
#   names (rmw_qos_*_policy_to_str in rmw/src/qos_string_conversions.c: system_default,
#   keep_last, keep_all, reliable, best_effort, best_available, transient_local, volatile,
#   automatic, manual_by_topic) and 'unknown' for UNKNOWN; up to version 8 they were the
#   enum integers. Durations are rmw_time_t maps {sec, nsec}: unspecified (the default) is
#   {0, 0}, infinite is RMW_DURATION_INFINITE (rmw/include/rmw/time.h).
# - rosbag2_storage/include/rosbag2_storage/yaml.hpp, convert<TopicMetadata>: metadata.yaml
#   holds that list as a YAML sequence from version 9 (a YAML string before).
# - rosbag2_storage_mcap/src/mcap_storage.cpp, create_topic: the MCAP channel's
#   ``offered_qos_profiles`` metadata is the same list dumped to a YAML string
#   (serialize_rclcpp_qos_vector, version 9).
# Reading, qos.cpp's decode tells the two spellings apart per profile and maps the
# Foxy-era "infinite" durations of Cyclone DDS, Fast DDS and Connext to
# RMW_DURATION_INFINITE; qos_from_dict does the same.
QOS_KEYS = ('history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan',
            'liveliness', 'liveliness_lease_duration', 'avoid_ros_namespace_conventions')
RMW_DURATION_INFINITE = (9223372036, 854775807)
# Fast DDS's and Connext's (Cyclone's was 2**63 - 1 ns, i.e. RMW_DURATION_INFINITE itself)
_FOXY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


def qos_from_dict(d: dict):
    """A rosbags Qos from one profile map: v9 names or v8 integers (rmw enum values), as
    rosbag2 reads them; an unknown name or value is UNKNOWN, a missing policy its default."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def enum(cls, value, default):
        if value is None:
            return default
        try:
            return cls[value.upper()] if isinstance(value, str) else cls(int(value))
        except (KeyError, ValueError):
            return cls.UNKNOWN

    def tm(value):
        if value is None:
            return QosTime(0, 0)
        if isinstance(value, dict):
            t = (int(value.get('sec', 0)), int(value.get('nsec', 0)))
        else:
            t = (int(value[0]), int(value[1]))
        if t in _FOXY_INFINITE:
            t = RMW_DURATION_INFINITE
        return QosTime(*t)

    return Qos(enum(QosHistory, d.get('history'), QosHistory.KEEP_LAST), int(d.get('depth', 10)),
               enum(QosReliability, d.get('reliability'), QosReliability.RELIABLE),
               enum(QosDurability, d.get('durability'), QosDurability.VOLATILE),
               tm(d.get('deadline')), tm(d.get('lifespan')),
               enum(QosLiveliness, d.get('liveliness'), QosLiveliness.AUTOMATIC),
               tm(d.get('liveliness_lease_duration')),
               bool(d.get('avoid_ros_namespace_conventions', False)))


def _yaml_load(text: str):
    from ruamel.yaml import YAML
    try:
        return YAML(typ='safe').load(text)
    except Exception:  # noqa: BLE001 - bad YAML in a bag is data, not a crash
        return None


def qos_list(qos) -> list:
    """rosbags Qos objects from what a bag or a caller holds: Qos objects, profile dicts
    (v8 or v9), a list of them, or a YAML string of such a list (a channel's
    ``offered_qos_profiles``, v8 or v9); unreadable entries are left out."""
    from rosbags.interfaces import Qos
    if isinstance(qos, str):
        qos = _yaml_load(qos) if qos.strip() else []
    if not isinstance(qos, (list, tuple)):
        return []
    out = []
    for q in qos:
        if isinstance(q, Qos):
            out.append(q)
        elif isinstance(q, dict):
            try:
                out.append(qos_from_dict(q))
            except (TypeError, ValueError, AttributeError, IndexError):
                continue
    return out


def qos_profiles(qos) -> list[dict]:
    """offered_qos_profiles as rosbag2 Jazzy's metadata.yaml holds them (version 9), from
    anything ``qos_list`` takes (so also a bag's v8 or v9 YAML; safe YAML, never code)."""
    return [{'history': q.history.name.lower(), 'depth': int(q.depth),
             'reliability': q.reliability.name.lower(),
             'durability': q.durability.name.lower(),
             'deadline': {'sec': q.deadline.sec, 'nsec': q.deadline.nsec},
             'lifespan': {'sec': q.lifespan.sec, 'nsec': q.lifespan.nsec},
             'liveliness': q.liveliness.name.lower(),
             'liveliness_lease_duration': {'sec': q.liveliness_lease_duration.sec,
                                           'nsec': q.liveliness_lease_duration.nsec},
             'avoid_ros_namespace_conventions': bool(q.avoid_ros_namespace_conventions)}
            for q in qos_list(qos)]


def yaml_dump(data, stream) -> None:
    """Block-style YAML with keys in the order given, as yaml-cpp (rosbag2) writes them."""
    from ruamel.yaml import YAML
    yaml = YAML(typ='safe')
    yaml.default_flow_style = False
    yaml.sort_base_mapping_type_on_output = False
    yaml.width = 4096
    yaml.dump(data, stream)


def dump_qos(qos) -> str:
    """A channel's ``offered_qos_profiles`` as rosbag2 Jazzy writes it: the v9 profile list
    as a YAML string ('[]' for none). Takes anything ``qos_list`` does."""
    from io import StringIO
    out = StringIO()
    yaml_dump(qos_profiles(qos), out)
    return out.getvalue().strip()



def _default(store, desc):
    """The zero value of a rosbags field description (a field the bag's schema lacks)."""
    import numpy as np
    from rosbags.typesys.base import Nodetype
    kind, sub = desc
    if kind == Nodetype.BASE:
        return '' if sub[0] in ('string', 'wstring') else (False if sub[0] == 'bool' else 0)
    if kind == Nodetype.NAME:
        cls = store.types[sub]
        return cls(*(_default(store, d) for _n, d in store.fielddefs[sub][1]))
    inner, _size = sub
    if inner[0] == Nodetype.BASE and inner[1][0] not in ('string', 'wstring'):
        name = inner[1][0]
        return np.zeros(0, np.uint8 if name in ('byte', 'char') else np.dtype(name))
    return []


def current_cdr(msgtype: str, data: str, raw: bytes) -> bytes:
    """``raw``, recorded under the bag's schema ``data``, as this version's definition
    serialises it: fields the bag lacks take their zero value (an unsigned message, as an
    older sim sent it), and a ``checksum`` is 0 (none), since the CRC covered the old bytes;
    the bytes unchanged when the schemas agree."""
    if schema_matches(msgtype, data):
        return raw
    old = bag_typestore(msgtype, data).deserialize_cdr(raw, msgtype)
    store = typestore()
    values = [0 if name == 'checksum' else
              getattr(old, name) if hasattr(old, name) else _default(store, desc)
              for name, desc in store.fielddefs[msgtype][1]]
    return bytes(store.serialize_cdr(store.types[msgtype](*values), msgtype))
