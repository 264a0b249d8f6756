"""A reason a message or file was refused, as it is stored, published and logged: cut to
``REASON_CHARS``. Reasons quote what was refused (an env id, a strategy, a run id, the
names of a policy's layers), and that text is whatever a sender chose: unbounded, it
would travel in every ``last_rejection`` of the statistics and fill the logs."""
from __future__ import annotations

REASON_CHARS = 200


def bounded(text) -> str:
    """``text`` (any object, as str) of at most ``REASON_CHARS`` characters; a cut one
    ends with '...'."""
    text = str(text)
    return text if len(text) <= REASON_CHARS else text[:REASON_CHARS - 3] + '...'
