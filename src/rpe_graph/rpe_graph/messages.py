"""The one lookup from a ROS interface type name to its Python class (the recorder, the bag
player and the topic env all resolve ``pkg/msg/Name`` strings here)."""
from __future__ import annotations

import importlib


def msg_class(type_name: str):
    """The class of ``pkg/msg/Name`` or ``pkg/srv/Name``; ImportError, AttributeError or
    ValueError when it is not there."""
    pkg, kind, name = str(type_name).split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)
