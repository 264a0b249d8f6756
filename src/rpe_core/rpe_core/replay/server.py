"""The replay server: a ROS-free table of transitions, like a Reverb table.

It owns everything the replay node does that is not message conversion:

- the buffer and its strategy (created on the first transitions when no dims are given);
- **delivery**: one ``Ledger`` per sim (``rpe_core.transport.delivery``), so a resent, duplicated
  or out-of-order message never stores a transition twice or leaves a silent hole;
- the **rate limiter** (``SampleToInsertRatio``) and the *staging* of transitions that
  arrive beyond its allowance (received, counted, not yet sampleable, never dropped);
- sampling and priority updates, with the generation and stale checks of the buffer;
- the **flow state** the sims pace themselves by (``flow``), and what the server waits
  for (``waiting_for``);
- **snapshots**: durable, checked (a manifest with a checksum per entry), the last two
  kept, restoring buffer, staging, counters and the ledgers, so a restarted replay knows
  exactly which steps of each sim it holds.

The replay node converts messages and calls this; the in-process trainer can use the
same object with no graph at all.
"""
from __future__ import annotations

import collections
import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .. import integrity
from ..transport.delivery import Ledger, Ledgers
from .api import ROLE_SCORE, SampledBatch, TransitionBatch
from .buffer import ReplayBuffer
from .rate_limiter import SampleToInsertRatio
from . import defaults, snapshot

# Sample status codes (the same values as rpe_interfaces/srv/SampleBatch).
OK, NOT_READY, BAD_SIZE, RATE_LIMITED, INTERNAL_ERROR = 0, 1, 2, 3, 4


@dataclass
class InsertOutcome:
    stored: int = 0           # new steps taken (stored or staged)
    duplicates: int = 0       # steps already received (a resend), skipped
    lost: int = 0             # steps the sim declared lost (never sendable)
    orphaned: int = 0         # steps of a restarted sim's previous process (see delivery)
    out_of_order: bool = False  # a gap before this message: discarded, the sim resends


@dataclass
class SampleResult:
    status: int
    message: str = ''
    batch: object = None      # SampledBatch when status == OK


@dataclass
class FlowState:
    inserts: int              # received (stored + staged): what the sims account for
    allowed_inserts: int
    batches_served: int
    sampling_allowed: bool
    samples_per_insert: float
    sim_ids: list = field(default_factory=list)
    receipts: list = field(default_factory=list)   # ledger next_seq per sim
    durable: list = field(default_factory=list)    # ledger durable per sim


@dataclass
class Counters:
    batches_served: int = 0
    sampled_rows: int = 0
    rate_limited_requests: int = 0
    stale_updates: int = 0
    duplicate_transitions: int = 0
    out_of_order_messages: int = 0
    lost_transitions: int = 0


class ReplayServer:
    def __init__(self, capacity: int, strategy: str, strategy_options: dict | None = None, *,
                 seed: int = 0, min_size_to_sample: int = defaults.MIN_SIZE_TO_SAMPLE,
                 samples_per_insert: float = defaults.SAMPLES_PER_INSERT,
                 error_buffer: float = defaults.ERROR_BUFFER,
                 max_batch_size: int = defaults.MAX_BATCH_SIZE, obs_dim: int = 0,
                 act_dim: int = 0, epoch: int | None = None):
        self.capacity = int(capacity)
        self.strategy_name = strategy
        self.strategy_options = dict(strategy_options or {})
        self.max_batch_size = int(max_batch_size)
        self.rng = np.random.default_rng(seed)
        self.limiter = SampleToInsertRatio(samples_per_insert, min_size_to_sample, error_buffer)
        # Ever-changing per process start: a sim that sees a new epoch knows this server
        # restarted and resends what the restored ledger lacks.
        self.epoch = int(epoch if epoch is not None else time.time_ns() & (2**63 - 1))
        self.buffer: ReplayBuffer | None = None
        self.ledgers = Ledgers()
        self.counters = Counters()
        self.restored_counters: dict[str, int] = {}   # extra_counters of the last restore
        self.staged: collections.deque = collections.deque()   # TransitionBatch, log_prob in it
        self.staged_count = 0
        # Algorithm 1 in the graph: stored rows not yet scored ride along with the next
        # batch (ROLE_SCORE), at most ``max_score_rows`` of them, for the learner to score.
        self.scored_upto = 0
        self.max_score_rows = 4 * 256
        if obs_dim > 0 and act_dim > 0:
            self.ensure_buffer(obs_dim, act_dim)
        # Validate the strategy name and options now, not on the first message.
        ReplayBuffer(16, 1, 1, strategy, **self.strategy_options)

    # ------------------------------------------------------------------ sizes
    def ensure_buffer(self, obs_dim: int, act_dim: int) -> ReplayBuffer:
        if self.buffer is None:
            self.buffer = ReplayBuffer(self.capacity, obs_dim, act_dim, self.strategy_name,
                                       **self.strategy_options)
        return self.buffer

    @property
    def stored(self) -> int:
        return self.buffer.inserts if self.buffer is not None else 0

    @property
    def received(self) -> int:
        return self.stored + self.staged_count

    @property
    def dims(self) -> tuple[int, int] | None:
        if self.buffer is None:
            return None
        return self.buffer.storage.obs_dim, self.buffer.storage.act_dim

    # ------------------------------------------------------------------ inserting
    def insert(self, source: str, seq: int, batch: TransitionBatch, *, epoch: int = 0,
               declared_lost: int = 0, log_prob=None) -> InsertOutcome:
        """Take the steps [seq, seq + len(batch)) of ``source``'s stream, each exactly once.

        - ``seq == next_seq``: stored (or staged, beyond the limiter's allowance).
        - overlaps what was received (a resend): only the new tail is taken.
        - ``seq > next_seq``: a gap. Unless the sim declares the missing steps lost
          (``declared_lost`` covers the gap), the message is discarded and the ledger
          stays put, so the sim sees its receipts stall and resends from the gap.
        Only call this with a batch that passed validation (``wire.read_transitions``).
        ``log_prob`` (``wire.read_log_prob``), when given, replaces the batch's own.
        """
        n = len(batch)
        admission = self.ledgers.admit(source, int(seq), n, int(epoch), int(declared_lost))
        outcome = InsertOutcome(duplicates=admission.skip, lost=admission.lost,
                                orphaned=admission.orphaned,
                                out_of_order=admission.out_of_order)
        self.counters.lost_transitions += admission.lost + admission.orphaned
        if admission.out_of_order:
            self.counters.out_of_order_messages += 1
            return outcome
        self.counters.duplicate_transitions += admission.skip
        if admission.take == 0:
            return outcome
        if log_prob is not None:
            batch = dataclasses.replace(batch, log_prob=log_prob)
        if admission.skip:
            batch = batch.slice(admission.skip)
        self.ensure_buffer(batch.obs.shape[1], batch.action.shape[1])
        self.staged.append(batch)
        self.staged_count += len(batch)
        outcome.stored = len(batch)
        self.store_staged()
        return outcome

    def store_staged(self) -> None:
        """Move staged steps into the buffer as far as the limiter allows.

        Steps that arrive beyond the allowance (sims overshoot by what they have in
        flight) wait here, so the ratio of batches to *stored* steps holds exactly.
        """
        allowed = self.limiter.allowed_inserts(self.counters.batches_served)
        while self.staged:
            room = allowed - self.buffer.inserts
            if room <= 0:
                return
            batch = self.staged[0]
            if len(batch) > room:   # store the part that fits, keep the rest staged
                self.staged[0] = batch.slice(room)
                batch = batch.slice(0, room)
            else:
                self.staged.popleft()
            self._add(batch)
            self.staged_count -= len(batch)

    def _add(self, batch: TransitionBatch) -> np.ndarray:
        return self.buffer.add(**batch.arrays(), log_prob=batch.log_prob)

    # ------------------------------------------------------------------ sampling
    def sample(self, batch_size: int, actor_batch_size: int = 0) -> SampleResult:
        actor_size = actor_batch_size or batch_size
        if not (0 < batch_size <= self.max_batch_size and 0 < actor_size <= self.max_batch_size):
            return SampleResult(BAD_SIZE, f'batch_size must be in 1..{self.max_batch_size}, '
                                f'got {batch_size}' + (f' (actor_batch_size {actor_size})'
                                                       if actor_size != batch_size else ''))
        stored = self.stored
        if stored < self.limiter.min_size_to_sample:
            return SampleResult(NOT_READY, f'{stored} transitions stored, sampling starts at '
                                f'{self.limiter.min_size_to_sample}')
        if not self.limiter.can_sample(stored, self.counters.batches_served):
            self.counters.rate_limited_requests += 1
            return SampleResult(RATE_LIMITED, 'sample-to-insert ratio would exceed '
                                f'{self.limiter.samples_per_insert} '
                                f'(+{self.limiter.error_buffer})')
        try:
            batch = self.buffer.sample(batch_size, self.rng, actor_batch_size=actor_size)
        except Exception as exc:   # a request must never kill the server
            return SampleResult(INTERNAL_ERROR, f'sampling failed: {exc!r}')
        self.counters.batches_served += 1
        self.counters.sampled_rows += batch_size
        self.store_staged()
        if self.buffer.strategy.score_on_insert:
            batch = self._with_rows_to_score(batch)
        return SampleResult(OK, batch=batch)

    def _with_rows_to_score(self, batch: SampledBatch) -> SampledBatch:
        """Append the rows stored since the last batch (the newest ``max_score_rows`` when
        more are waiting: older ones keep the running max priority they got)."""
        inserts, capacity = self.buffer.inserts, self.buffer.capacity
        # As rpe-train: the random warm-up's rows are not scored.
        first = max(self.scored_upto, self.limiter.min_size_to_sample,
                    inserts - min(self.max_score_rows, capacity))
        self.scored_upto = inserts
        if first >= inserts:
            return batch
        idx = np.arange(first, inserts, dtype=np.int64) % capacity
        new = self.buffer.storage.get(idx)
        return SampledBatch(
            data=TransitionBatch.concat([batch.data, new]), indices=np.concatenate([batch.indices, idx]),
            weights=np.concatenate([batch.weights, np.ones(len(idx), np.float32)]),
            roles=np.concatenate([batch.roles, np.full(len(idx), ROLE_SCORE, np.uint8)]),
            generation=batch.generation)

    def update_priorities(self, indices: np.ndarray, priorities: np.ndarray,
                          generation: int) -> int:
        """Apply valid entries; returns how many entries were invalid (out of range,
        negative or not finite). Stale entries are counted in ``counters``."""
        if self.buffer is None:
            return int(indices.size)
        signed = self.buffer.strategy.signed_priorities   # signed_rpe: priorities < 0 too
        valid = ((indices >= 0) & (indices < self.buffer.size) & np.isfinite(priorities)
                 & ((priorities >= 0) | signed))
        _, stale = self.buffer.update_priorities(indices[valid], priorities[valid], generation)
        self.counters.stale_updates += stale
        return int((~valid).sum())

    # ------------------------------------------------------------------ state
    def flow(self) -> FlowState:
        served = self.counters.batches_served
        sim_ids, receipts, durable = self.ledgers.receipts()
        return FlowState(
            inserts=self.received, allowed_inserts=self.limiter.allowed_inserts(served),
            batches_served=served,
            sampling_allowed=self.limiter.can_sample(self.stored, served),
            samples_per_insert=self.limiter.samples_per_insert,
            sim_ids=sim_ids, receipts=receipts, durable=durable)

    def waiting_for(self) -> str:
        stored = self.stored
        if stored < self.limiter.min_size_to_sample:
            return (f'transitions from sims: {stored} stored, sampling starts at '
                    f'{self.limiter.min_size_to_sample}')
        if not self.limiter.can_sample(stored, self.counters.batches_served):
            return 'transitions from sims: the sample-to-insert ratio holds sampling back'
        return ''

    def snapshot(self, path: str, extra_counters: dict | None = None) -> int:
        """Write everything needed to continue to ``path`` durably (``rpe_core.integrity``:
        a manifest with the step covered and a checksum per entry; temp file, fsync,
        rename, fsync of the directory), keeping the one it replaces as the previous
        (``replay.1.npz``); returns the steps received that the snapshot covers. Every
        counter goes with it (and ``extra_counters``, the caller's: ``restored_counters``
        after a restore), so counts add up across process lifetimes."""
        if self.buffer is None:
            return 0
        state = self.buffer.state_dict()
        obs_dim, act_dim = self.dims
        state.update(obs_dim=np.array(obs_dim), act_dim=np.array(act_dim),
                     batches_served=np.array(self.counters.batches_served),
                     sampled_rows=np.array(self.counters.sampled_rows),
                     ledger_ids=np.array(list(self.ledgers), dtype=str),
                     ledger_next=np.array([g.next_seq for g in self.ledgers.values()],
                                          dtype=np.int64),
                     ledger_epoch=np.array([g.epoch for g in self.ledgers.values()],
                                           dtype=np.uint64))
        for name, value in dataclasses.asdict(self.counters).items():
            state[f'counters/{name}'] = np.array(int(value))
        for name, value in (extra_counters or {}).items():
            state[f'extra_counters/{name}'] = np.array(int(value))
        if self.staged:     # the row arrays only: restored staged steps have no log_prob
            staged = TransitionBatch.concat(self.staged).arrays()
            state.update({f'staged/{name}': values for name, values in staged.items()})
        integrity.save_npz_keeping_previous(path, state, self.received)
        self.ledgers.mark_durable()
        return self.received

    def restore_newest(self, path: str, on_refused=None) -> str | None:
        """Continue from the newest intact snapshot of ``path`` and its previous one;
        returns the file used, None when there is none. A refused one (truncated, a key
        missing, a checksum mismatch) goes to ``on_refused(CorruptFile, moved_to)`` and is
        renamed to NAME.corrupt, so no later snapshot overwrites it. When every snapshot
        is refused, CorruptFile is raised: never continue empty over a corrupt file."""
        def refuse(exc):
            moved = integrity.quarantine(exc.path)
            if on_refused is not None:
                on_refused(exc, moved)
        found = integrity.read_npz_newest(path, refuse, self._check_dims)
        if found is None:
            return None
        self._restore_state(found[0])
        return str(found[2])

    def restore(self, path: str) -> None:
        """Continue from the snapshot ``path`` (CorruptFile if it is not intact or not of
        this replay's dims)."""
        state = integrity.read_npz(path)[0]
        self._check_dims(state, path)
        self._restore_state(state)

    def _check_dims(self, state: dict, path) -> None:
        """A snapshot of other dims than this replay was sized with is refused like a
        damaged one (``snapshot.check_dims``): restoring it would resize the replay,
        which would then refuse every real transition."""
        snapshot.check_dims(state, path, self.dims)

    def _restore_state(self, state: dict) -> None:
        self.buffer = None
        self.ensure_buffer(int(state['obs_dim']), int(state['act_dim']))
        self.buffer.load_state_dict(state)
        self.counters = Counters(batches_served=int(state.get('batches_served', 0)),
                                 sampled_rows=int(state.get('sampled_rows', 0)))
        for name in dataclasses.asdict(self.counters):
            if f'counters/{name}' in state:
                setattr(self.counters, name, int(state[f'counters/{name}']))
        self.restored_counters = {k.split('/', 1)[1]: int(v) for k, v in state.items()
                                  if k.startswith('extra_counters/')}
        self.ledgers = Ledgers()
        if 'ledger_ids' in state:
            for sim, nxt, ep in zip(state['ledger_ids'].tolist(), state['ledger_next'].tolist(),
                                    state['ledger_epoch'].tolist()):
                self.ledgers[str(sim)] = Ledger(next_seq=int(nxt), epoch=int(ep),
                                                durable=int(nxt))
        self.staged.clear()
        self.staged_count = 0
        if 'staged/reward' in state:
            batch = TransitionBatch.from_arrays(state, prefix='staged/')
            self.staged.append(batch)
            self.staged_count = len(batch)
        self.scored_upto = self.buffer.inserts

    def finish_rebuild(self) -> int:
        """After a rebuild from the bag (``rpe_core.replay.rebuild``: recorded messages
        through ``insert``): store every staged step, whatever the limiter allows (they
        were all received and recorded before), and set the batches served to what the
        ratio allows at that size (credit 0: the learner neither floods nor waits); the
        rows are durable (in the bag). The strategy's insert rule gave them priorities.
        Returns the steps stored."""
        while self.staged:
            self._add(self.staged.popleft())
        self.staged_count = 0
        if self.buffer is None:
            return 0
        inserts = self.buffer.inserts
        if self.limiter.enabled:
            self.counters.batches_served = max(self.counters.batches_served, int(
                self.limiter.samples_per_insert * (inserts - self.limiter.min_size_to_sample)))
        self.ledgers.mark_durable()
        self.scored_upto = inserts
        return inserts

    def counters_dict(self) -> dict:
        return dataclasses.asdict(self.counters)
