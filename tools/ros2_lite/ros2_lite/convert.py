"""Message -> ordered dict -> YAML, with rosidl_runtime_py's semantics (message_to_yaml).

Same output as ros2cli's ``ros2 topic echo`` (PyYAML block style, width=maxsize), except
that non-empty numeric sequences are rendered here directly: PyYAML takes ~3 s for a
100k-element float array, this takes milliseconds and gives the same text.
"""
from __future__ import annotations

import array
import sys
from collections import OrderedDict

import yaml

try:  # the message classes' SLOT_TYPES are rosidl_parser definitions
    from rosidl_parser import definition as _idl
except ImportError:  # pragma: no cover
    _idl = None


def is_message(value) -> bool:
    return hasattr(value, 'get_fields_and_field_types') and hasattr(value, 'SLOT_TYPES')


def _type_name(value_type) -> str:
    if _idl is None:
        return 'unknown'
    if isinstance(value_type, _idl.BasicType):
        return value_type.typename
    if isinstance(value_type, _idl.AbstractString):
        return 'string'
    if isinstance(value_type, _idl.AbstractWString):
        return 'wstring'
    if isinstance(value_type, _idl.NamedType):
        return value_type.name
    if isinstance(value_type, _idl.NamespacedType):
        return '/'.join(value_type.namespaced_name())
    return 'unknown'


def _abbreviate(value, field_type) -> str:
    name = _type_name(field_type.value_type)
    if isinstance(field_type, _idl.Array):
        return f'<array type: {name}[{field_type.size}]>'
    if isinstance(field_type, _idl.BoundedSequence):
        return f'<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>'
    if isinstance(field_type, _idl.UnboundedSequence):
        return f'<sequence type: {name}, length: {len(value)}>'
    return 'unknown'


class _NumSeq:
    """A numeric sequence, already rendered item by item (see ``message_to_yaml``)."""
    __slots__ = ('items',)

    def __init__(self, items: list[str]):
        self.items = items


def _float_text(x: float) -> str:
    # PyYAML's SafeRepresenter.represent_float
    if x != x:
        return '.nan'
    if x == float('inf'):
        return '.inf'
    if x == float('-inf'):
        return '-.inf'
    text = repr(x).lower()
    if '.' not in text and 'e' in text:
        text = text.replace('e', '.0e', 1)
    return text


def _render_numbers(values: list) -> list[str] | None:
    if not values:
        return None
    first = values[0]
    if isinstance(first, bool):
        if all(isinstance(v, bool) for v in values):
            return ['true' if v else 'false' for v in values]
        return None
    if isinstance(first, float) and all(type(v) is float for v in values):
        return [_float_text(v) for v in values]
    if isinstance(first, int) and all(type(v) is int for v in values):
        return [str(v) for v in values]
    return None


def message_to_ordereddict(msg, *, truncate_length=None, no_arr=False, no_str=False,
                           _fast=False) -> OrderedDict:
    d = OrderedDict()
    for field_name, field_type in zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES):
        d[field_name] = _convert_value(
            getattr(msg, field_name, None), field_type=field_type,
            truncate_length=truncate_length, no_arr=no_arr, no_str=no_str, _fast=_fast)
    return d


def _convert_value(value, *, field_type=None, truncate_length=None, no_arr=False,
                   no_str=False, _fast=False):
    kw = dict(truncate_length=truncate_length, no_arr=no_arr, no_str=no_str, _fast=_fast)
    if isinstance(value, bytes):
        if truncate_length is not None and len(value) > truncate_length:
            return ''.join(chr(c) for c in value[:truncate_length]) + '...'
        return ''.join(chr(c) for c in value)
    if isinstance(value, str):
        if no_str:
            return f'<string length: <{len(value)}>>'
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + '...'
        return value
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == 'ndarray':
        typename = tuple if isinstance(value, tuple) else list
        if no_arr and field_type is not None and _idl is not None:
            return _abbreviate(value, field_type)
        truncated = truncate_length is not None and len(value) > truncate_length
        if truncated:
            value = value[:truncate_length]
        if isinstance(value, array.array) or type(value).__name__ == 'ndarray':
            items = value.tolist()  # python scalars, fast
        else:
            items = list(value)
        if _fast and typename is list:
            rendered = _render_numbers(items)
            if rendered is not None:
                if truncated:
                    rendered.append("'...'")
                return _NumSeq(rendered)
        items = [_convert_value(v, truncate_length=truncate_length, no_arr=no_arr,
                                no_str=no_str, _fast=_fast) for v in items]
        if truncated:
            items.append('...')
        return typename(items)
    if isinstance(value, dict):
        return type(value)((_convert_value(k), _convert_value(v, **kw)) for k, v in value.items())
    if hasattr(value, 'item') and type(value).__module__ == 'numpy':
        return value.item()
    if isinstance(value, (bool, int, float)) or value is None:
        return value
    return message_to_ordereddict(value, **kw)


class _Dumper(yaml.Dumper):
    pass


def _represent_ordereddict(dumper, data):
    items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.nodes.MappingNode('tag:yaml.org,2002:map', items)


_Dumper.add_representer(OrderedDict, _represent_ordereddict)

_TOKEN = 'RPE2LITESEQ'


def message_to_yaml(msg, *, truncate_length=None, no_arr=False, no_str=False,
                    flow_style=False) -> str:
    """rosidl_runtime_py.message_to_yaml, fast for long numeric arrays."""
    fast = not flow_style
    data = message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str, _fast=fast)
    if not fast:
        return yaml.dump(data, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize,
                         default_flow_style=flow_style)
    seqs: list[_NumSeq] = []

    def substitute(obj):
        if isinstance(obj, _NumSeq):
            seqs.append(obj)
            return f'{_TOKEN}{len(seqs) - 1}X'
        if isinstance(obj, OrderedDict):
            return OrderedDict((k, substitute(v)) for k, v in obj.items())
        if isinstance(obj, (list, tuple)):
            return type(obj)(substitute(v) for v in obj)
        return obj

    text = yaml.dump(substitute(data), Dumper=_Dumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=False)
    if not seqs:
        return text
    out = []
    for line in text.splitlines(keepends=True):
        pos = line.find(': ' + _TOKEN)
        if pos < 0 or not line.rstrip('\n').endswith('X'):
            out.append(line)
            continue
        index = int(line[pos + 2 + len(_TOKEN):].rstrip('\n')[:-1])
        # the key starts after the indentation and any '- ' of enclosing sequences
        head = line[:pos]
        column = len(head) - len(head.lstrip(' -')) if head.lstrip(' -') else len(head)
        indent = ' ' * column
        out.append(head + ':\n')
        out.append(''.join(f'{indent}- {item}\n' for item in seqs[index].items))
    return ''.join(out)


def message_to_csv(msg, *, truncate_length=None, no_arr=False, no_str=False) -> str:
    """rosidl_runtime_py.message_to_csv."""
    def to_string(val, field_type=None):
        if isinstance(val, (list, tuple, array.array)) or type(val).__name__ == 'ndarray':
            if no_arr and field_type is not None and _idl is not None:
                return _abbreviate(val, field_type)
            parts = []
            for i, v in enumerate(val.tolist() if hasattr(val, 'tolist') else val):
                if truncate_length is not None and i >= truncate_length:
                    parts.append('...')
                    break
                parts.append(to_string(v))
            return ','.join(parts)
        if isinstance(val, (bool, bytes, float, int, str)) or type(val).__module__ == 'numpy':
            if no_str and isinstance(val, str):
                val = f'<string length: <{len(val)}>>'
            elif isinstance(val, (bytes, str)) and truncate_length is not None \
                    and len(val) > truncate_length:
                val = val[:truncate_length] + (b'...' if isinstance(val, bytes) else '...')
            return str(val)
        return message_to_csv(val, truncate_length=truncate_length, no_arr=no_arr,
                              no_str=no_str)

    return ','.join(to_string(getattr(msg, name), ftype) for name, ftype in
                    zip(msg.get_fields_and_field_types().keys(), msg.SLOT_TYPES))
