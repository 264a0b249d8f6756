"""One name, one sim: a second live node with a name taken in the run is refused.

The replay keeps one delivery ledger per sim name, so two live sims with one name would
mix two streams in one ledger (each resending the other's "gaps") and lose steps. Two
checks keep a name to one process:

- at start, ``refuse_taken_name(node)``: a graph probe. A node with this node's name and
  namespace already on the graph refuses the start: ValueError, one line, exit 2 in
  ``graph.run_node``. (``train`` restarts a killed child only once the dead process'
  DDS participant has left the graph, within ``LEAVE_S``, so a restart is not refused);
- at run time, ``EpochWatch`` at the consumer: a sim's epoch changes once per process
  start, never back. A message with an epoch that an earlier one replaced means two
  processes send under one name (interleaved epochs): refused, with one line.

``train`` probes its namespace the same way (``duplicate_names``) and stops with a
non-zero exit when a name of the run is taken twice.
"""
from __future__ import annotations

import time

PROBE_S = 3.0     # discovery of the nodes already on the graph (one host: < 1 s mostly)
LEAVE_S = 30.0    # longer than a killed participant's lease (Fast DDS: 20 s)


def duplicate_names(node, namespace: str | None = None) -> list[str]:
    """Fully qualified names that more than one node on ``node``'s domain has, in
    ``namespace`` (default: the node's own)."""
    namespace = namespace if namespace is not None else node.get_namespace()
    seen: dict[str, int] = {}
    for name, ns in node.get_node_names_and_namespaces():
        if ns == namespace:
            full = f'{ns.rstrip("/")}/{name}'
            seen[full] = seen.get(full, 0) + 1
    return sorted(n for n, count in seen.items() if count > 1)


def refuse_taken_name(node, probe_s: float = PROBE_S) -> None:
    """Raise ValueError when another node with ``node``'s name is seen on the graph
    within ``probe_s`` (the discovery of the nodes already there). A refused node stays
    ``probe_s`` on the graph first, so that ``train``'s probe sees the two as well."""
    me = node.get_fully_qualified_name()
    deadline = time.monotonic() + probe_s
    while time.monotonic() < deadline:
        if me in duplicate_names(node):
            time.sleep(probe_s)
            raise ValueError(f'a node named {me} is already live in this run; refusing to '
                             'start a second one (give each sim its own name: '
                             '-r __node:=sim_N)')
        time.sleep(0.1)


class EpochWatch:
    """Per sim name: the epoch now sending, and those it replaced."""

    def __init__(self):
        self.current: dict[str, int] = {}
        self.retired: dict[str, set] = {}
        self.refused: dict[str, int] = {}

    def check(self, sim: str, epoch: int) -> str | None:
        """None for a message this sim's stream may take; else the one-line reason."""
        if epoch == 0:   # an unsequenced producer (a tool): no stream to keep apart
            return None
        now = self.current.get(sim)
        if now is None or epoch == now:
            self.current[sim] = epoch
            return None
        retired = self.retired.setdefault(sim, set())
        if epoch in retired:
            self.refused[sim] = self.refused.get(sim, 0) + 1
            return (f'two sims named {sim} are live in this run (epochs {epoch} and {now} '
                    f'interleave): messages of epoch {epoch} refused')
        retired.add(now)   # a restart: the earlier process never sends again
        self.current[sim] = epoch
        return None
