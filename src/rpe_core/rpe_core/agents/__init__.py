"""The learners and what they are made of: TD3 and SAC (``base``), the seed-batched TD3
(``batched_td3``), the update maths both share (``maths``), the networks (``nets``), mixed
precision (``precision``), the policy as it travels on the wire (``policy``), and the
TorchScript export of a trained actor (``torchscript``)."""
from .base import SACAgent, TD3Agent, UpdateResult, polyak, resolve_device

__all__ = ['SACAgent', 'TD3Agent', 'UpdateResult', 'polyak', 'resolve_device']
