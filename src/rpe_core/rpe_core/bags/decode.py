"""Vectorised CDR decoding of rpe_interfaces/msg/Transitions messages with numpy.

The decoder reads every message of a scan at once: field positions are computed per
message as arrays, then each field is gathered into (N, n) arrays. Every length is
bounds-checked against the message size, so a corrupt message is flagged, never read out
of bounds. ``bench/bag_io.py`` compares it with rosbags' deserializer.
"""
from __future__ import annotations

import numpy as np


def gather_u32(buf, pos):
    """The little-endian uint32 at each byte offset ``pos`` (as int64)."""
    return gather_elems(buf, pos, 1, np.uint32).reshape(-1).astype(np.int64)


ROW_COPY_MIN = 64   # elements per row from which one slice copy per row beats an index


def gather_elems(buf: np.ndarray, pos: np.ndarray, n: int, dtype) -> np.ndarray:
    """Rows of ``n`` little-endian ``dtype`` elements starting at byte offsets ``pos``.

    Short rows (K=1 messages): one fancy-index gather per alignment residue. Long rows
    (K*obs_dim floats): one slice copy per row, which needs no (rows x n) index array."""
    dtype = np.dtype(dtype).newbyteorder('<')
    size = dtype.itemsize
    out = np.empty((pos.size, n), dtype=dtype)
    if pos.size == 0 or n == 0:
        return out
    if n >= ROW_COPY_MIN:
        nbytes = n * size
        rows = out.view(np.uint8).reshape(pos.size, nbytes)
        for i, p in enumerate(pos.tolist()):
            rows[i] = buf[p:p + nbytes]
        return out
    ar = np.arange(n, dtype=np.int64)
    block = max(1, (1 << 22) // n)
    residue = pos % size
    for r in range(size):
        sel = np.nonzero(residue == r)[0]
        if sel.size == 0:
            continue
        view = buf[r:r + ((buf.size - r) // size) * size].view(dtype)
        if n == 1:
            out[sel, 0] = view[(pos[sel] - r) // size]
            continue
        for s in range(0, sel.size, block):
            rows = sel[s:s + block]
            idx = (pos[rows] - r) // size
            out[rows] = view[idx[:, None] + ar]
    return out


def decode_transitions(buf: np.ndarray, off: np.ndarray, length: np.ndarray):
    """Vectorised CDR decode of rpe_interfaces/msg/Transitions messages.

    Layout (XCDR1 / classic CDR little-endian, as rmw_fastrtps writes it): a 4-byte
    encapsulation header (00 01 00 00 = CDR_LE), then the fields; alignment is relative to
    the end of that header: a primitive of size s starts at a multiple of s; a string is
    uint32 length (incl. NUL) + bytes; a sequence is uint32 element count (aligned 4)
    followed by its elements aligned to the element size. Header = int32 sec, uint32
    nanosec, string frame_id. Then string env_id, string sim_id, uint32 obs_dim, act_dim,
    count, uint64 policy_version (align 8), uint64[] episode_id, uint32[] step_index,
    float32[] obs, action, reward, next_obs, uint8[] terminated, truncated.

    Returns a dict of per-message arrays (positions relative to the message start) and an
    ``ok`` mask; every length is bounds-checked against the message size, so a corrupt
    message is flagged, never read out of bounds.
    """
    m = off.size
    data = off + 4                     # alignment origin
    end = length - 4                   # usable bytes after the encapsulation header
    ok = length >= 4 + 12
    bad_encap = np.zeros(m, bool)
    if m:
        safe0 = np.where(length >= 4, off, 0)
        bad_encap = ((buf[safe0] != 0) | (buf[safe0 + 1] != 1)) & (length >= 4)
        ok &= ~bad_encap

    def u32(p):
        nonlocal ok
        ok &= (p + 4 <= end) & (p >= 0)
        return gather_u32(buf, np.where(ok, data + p, 0))

    def al(p, a):
        return (p + (a - 1)) & ~np.int64(a - 1)

    p = np.full(m, 8, np.int64)
    for _ in range(3):                  # frame_id, env_id, sim_id
        p = al(p, 4)
        n = u32(p)
        if _ == 1:
            env_pos, env_len = p + 4, n
        p = p + 4 + n
    p = al(p, 4)
    obs_dim, act_dim, count = u32(p), u32(p + 4), u32(p + 8)
    p = al(p + 12, 8) + 8               # policy_version
    n_ep = u32(p)
    p = p + 4
    p = np.where(n_ep > 0, al(p, 8), p) + 8 * n_ep
    fields = {}
    for name, size in (('step_index', 4), ('obs', 4), ('action', 4), ('reward', 4),
                       ('next_obs', 4), ('terminated', 1), ('truncated', 1)):
        p = al(p, 4)
        n = u32(p)
        p = p + 4
        fields[name] = (p.copy(), n)
        p = p + size * n
    ok &= p <= end
    return {'ok': ok, 'bad_encap': bad_encap, 'data': data, 'obs_dim': obs_dim,
            'act_dim': act_dim, 'count': count, 'n_ep': n_ep, 'env_pos': env_pos,
            'env_len': env_len, 'fields': fields}


def decode_strings(buf, data, pos, n, ok):
    out = np.empty(pos.size, dtype=object)
    for i in range(pos.size):
        if ok[i] and n[i] > 0:
            a = int(data[i] + pos[i])
            out[i] = buf[a:a + int(n[i]) - 1].tobytes().decode('utf8', 'replace')
        else:
            out[i] = ''
    return out

