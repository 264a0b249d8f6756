"""The one error type of bag I/O."""
from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read at all (missing, not a bag, no readable file)."""
