"""Transitions from a sim to the replay: the message payloads (``wire``), the sequenced,
credit-limited delivery with its retention and loss accounting (``delivery``), and the
collector that steps an env and feeds the delivery (``collector``)."""
