"""TransitionBatch's own row operations: slice, take, concat, arrays and from_arrays keep
every array (log_prob included) row-aligned, so no caller loops over field names."""
import numpy as np
import pytest

from rpe_core.replay.api import TransitionBatch


def _batch(n, start=0, log_prob=True):
    r = np.arange(start, start + n, dtype=np.float32)
    return TransitionBatch(obs=np.stack([r, -r], 1), action=np.stack([r / 100], 1), reward=r,
                           next_obs=np.stack([r + 1, -r - 1], 1),
                           terminated=(r % 2).astype(np.float32),
                           truncated=(r % 3 == 0).astype(np.float32),
                           log_prob=-r if log_prob else None)


def _rows(b):
    """Each row's values, so a mixed-up field shows as a wrong row."""
    cols = [b.obs, b.action, b.reward[:, None], b.next_obs, b.terminated[:, None],
            b.truncated[:, None]] + ([] if b.log_prob is None else [b.log_prob[:, None]])
    return np.concatenate(cols, 1)


def test_slice_cuts_every_array_log_prob_included():
    b = _batch(10)
    head, tail = b.slice(0, 4), b.slice(4)
    np.testing.assert_array_equal(_rows(head), _rows(b)[:4])
    np.testing.assert_array_equal(_rows(tail), _rows(b)[4:])
    assert len(head) == 4 and len(tail) == 6 and len(tail.log_prob) == 6
    assert b.slice(2, 5).obs.base is not None        # a view, no copy
    assert _batch(3, log_prob=False).slice(1).log_prob is None


def test_take_picks_rows_by_index_and_by_mask():
    b = _batch(6)
    order = np.array([5, 0, 3])
    np.testing.assert_array_equal(_rows(b.take(order)), _rows(b)[order])
    mask = b.reward > 2
    picked = b.take(mask)
    np.testing.assert_array_equal(_rows(picked), _rows(b)[mask])
    np.testing.assert_array_equal(picked.log_prob, -b.reward[mask])


def test_concat_appends_rows_and_keeps_log_prob_only_when_all_have_it():
    a, b = _batch(3), _batch(4, start=3)
    both = TransitionBatch.concat([a, b])
    np.testing.assert_array_equal(_rows(both), _rows(_batch(7)))
    mixed = TransitionBatch.concat([a, _batch(2, log_prob=False)])
    assert mixed.log_prob is None and len(mixed) == 5
    assert TransitionBatch.concat(iter([a])) is a     # one batch: as it is, no copy
    with pytest.raises(ValueError, match='at least one batch'):
        TransitionBatch.concat([])


def test_arrays_and_from_arrays_round_trip_the_row_fields():
    b = _batch(4)
    arrays = b.arrays()
    assert tuple(arrays) == TransitionBatch.ROW_FIELDS
    for name, values in arrays.items():
        assert values is getattr(b, name)
    state = {f'staged/{k}': v for k, v in arrays.items()}
    back = TransitionBatch.from_arrays(state, prefix='staged/')
    np.testing.assert_array_equal(_rows(back), _rows(_batch(4, log_prob=False)))
    assert back.log_prob is None
    del state['staged/truncated']
    with pytest.raises(KeyError, match='staged/truncated'):
        TransitionBatch.from_arrays(state, prefix='staged/')
