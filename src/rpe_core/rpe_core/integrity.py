"""Files that are checked, never trusted blindly: manifests, durable writes, the last two.

- ``write_durably(path, write)``: ``write(tmp)`` to a temporary file beside ``path``,
  fsync it, rename it over ``path``, fsync the directory. A crash at any point leaves
  either the old file or the new one, never a torn one, and the new one survives a power
  cut once this returns.
- npz files (replay snapshots, buffers) carry their manifest inside, in the entry
  ``manifest``: a JSON object with the format, the step the file covers, and the SHA-256
  of every other entry (its dtype, shape and bytes). ``read_npz`` refuses a file that is
  truncated, lacks the manifest or an entry it lists, or whose digest differs.
- Directories (agent checkpoints) carry ``manifest.json``: the step and the SHA-256 of
  every file (``write_dir_manifest``, ``verify_dir``).
- A refused file is never overwritten or deleted: ``quarantine`` renames it to
  ``NAME.corrupt`` (``NAME.corrupt.1``, ... if that exists), so a later save cannot land
  on it and it stays for inspection.

Every refusal is a ``CorruptFile`` (a ValueError) whose message names the file and what
is wrong with it in one line.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

MANIFEST_KEY = 'manifest'
DIR_MANIFEST = 'manifest.json'
FORMAT = 1
_CHUNK = 1 << 20


class CorruptFile(ValueError):
    def __init__(self, path, reason: str):
        self.path, self.reason = str(path), reason
        super().__init__(f'{path}: {reason}')


def fsync_dir(path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path) -> None:
    with open(path, 'rb+') as fh:
        os.fsync(fh.fileno())


def write_durably(path, write) -> None:
    """``write(tmp_path)``, then fsync, rename to ``path`` and fsync the directory."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        write(tmp)
        fsync_file(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    fsync_dir(path.parent)


def sha256_file(path) -> str:
    h = hashlib.sha256()
    with open(path, 'rb') as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _array_digest(arr: np.ndarray) -> str:
    arr = np.ascontiguousarray(arr)
    h = hashlib.sha256(f'{arr.dtype.str}{arr.shape}'.encode())
    h.update(memoryview(arr).cast('B') if arr.size else b'')
    return h.hexdigest()


def npz_manifest(state: dict, step: int) -> dict:
    return {'format': FORMAT, 'step': int(step),
            'sha256': {k: _array_digest(np.asarray(v)) for k, v in sorted(state.items())}}


def save_npz(path, state: dict, step: int) -> None:
    """``state`` and its manifest (covering ``step``) to ``path``, durably."""
    manifest = json.dumps(npz_manifest(state, step))

    def write(tmp):
        with open(tmp, 'wb') as fh:
            np.savez(fh, **state, **{MANIFEST_KEY: np.array(manifest)})
    write_durably(path, write)


def read_npz(path) -> tuple[dict, dict]:
    """(state, manifest) of an npz written by ``save_npz``; CorruptFile if it is not
    exactly what was written."""
    try:
        with np.load(path, allow_pickle=False) as f:
            state = {k: f[k] for k in f.files}
    except FileNotFoundError:
        raise
    except Exception as exc:   # noqa: BLE001 - truncated, bad zip, bad CRC, bad header
        raise CorruptFile(path, f'unreadable ({type(exc).__name__}: {exc})'[:300]) from None
    if MANIFEST_KEY not in state:
        raise CorruptFile(path, 'no manifest (not written by this version, or damaged)')
    try:
        manifest = json.loads(str(state.pop(MANIFEST_KEY)))
        digests = manifest['sha256']
        int(manifest['step'])
    except (ValueError, KeyError, TypeError) as exc:
        raise CorruptFile(path, f'manifest unreadable ({exc})') from None
    missing = sorted(set(digests) - set(state))
    if missing:
        raise CorruptFile(path, f'key {missing[0]} missing ({len(missing)} of {len(digests)} '
                          'listed in the manifest)')
    extra = sorted(set(state) - set(digests))
    if extra:
        raise CorruptFile(path, f'key {extra[0]} not in the manifest')
    for key, digest in digests.items():
        if _array_digest(state[key]) != digest:
            raise CorruptFile(path, f'checksum mismatch in {key}')
    return state, manifest


def write_dir_manifest(directory, step: int) -> None:
    """``manifest.json`` in ``directory``: the step and the SHA-256 of every file (each
    fsynced first), itself fsynced."""
    directory = Path(directory)
    files = {}
    for p in sorted(directory.iterdir()):
        if p.is_file() and p.name != DIR_MANIFEST:
            fsync_file(p)
            files[p.name] = sha256_file(p)
    payload = json.dumps({'format': FORMAT, 'step': int(step), 'sha256': files})
    with open(directory / DIR_MANIFEST, 'w') as fh:
        fh.write(payload)
        fh.flush()
        os.fsync(fh.fileno())
    fsync_dir(directory)


def verify_dir(directory, required=(), optional=()) -> dict:
    """The manifest of ``directory`` once every file it lists matches; CorruptFile else.
    ``required``: names the manifest must list (each then checked), ``optional``: names
    it may list besides; given either, any other name is refused, so a manifest cannot
    leave out a file the loader reads, nor list one it does not expect. A manifest that
    cannot be read for another cause than its absence or its content (EIO, ...) raises
    that OSError: the file may be sound, the disk not."""
    directory = Path(directory)
    try:
        manifest = json.loads((directory / DIR_MANIFEST).read_text())
        files = manifest['sha256']
        int(manifest['step'])
        if not isinstance(files, dict):
            raise TypeError('sha256 is not an object')
        names = sorted(files)
    except (FileNotFoundError, IsADirectoryError):
        raise CorruptFile(directory, f'no {DIR_MANIFEST}') from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise CorruptFile(directory / DIR_MANIFEST, f'unreadable ({exc})'[:300]) from None
    if required or optional:
        missing = sorted(set(required) - set(names))
        if missing:
            raise CorruptFile(directory / DIR_MANIFEST, f'{missing[0]} not listed '
                              f'(expected {", ".join(sorted(required))})')
        unexpected = sorted(set(names) - set(required) - set(optional))
        if unexpected:
            raise CorruptFile(directory / DIR_MANIFEST,
                              f'{unexpected[0]!r:.80} listed, not a file of this directory')
    for name in names:
        if not isinstance(name, str) or Path(name).name != name or name in ('', '.', '..'):
            raise CorruptFile(directory / DIR_MANIFEST, f'{name!r:.80} is not a file name')
        p = directory / name
        if not p.is_file():
            raise CorruptFile(p, 'missing (listed in the manifest)')
        if sha256_file(p) != files[name]:
            raise CorruptFile(p, 'checksum mismatch')
    return manifest


def quarantine(path) -> Path:
    """Rename a refused file or directory to NAME.corrupt[.N]; returns the new path."""
    path = Path(path)
    target = path.with_name(path.name + '.corrupt')
    n = 0
    while target.exists():
        n += 1
        target = path.with_name(f'{path.name}.corrupt.{n}')
    os.rename(path, target)
    try:
        fsync_dir(path.parent)
    except OSError:
        pass
    return target


def previous_path(path) -> Path:
    """Where the second-newest of a kept pair lives: replay.npz -> replay.1.npz."""
    path = Path(path)
    return path.with_name(f'{path.stem}.1{path.suffix}')


def save_npz_keeping_previous(path, state: dict, step: int) -> None:
    """``save_npz`` to ``path``; the file it replaces becomes ``previous_path(path)``.
    (A crash between the two renames leaves only the previous one: still a good file.)"""
    path = Path(path)
    tmp = path.with_name(f'.{path.name}.new')
    save_npz(tmp, state, step)
    if path.exists():
        os.replace(path, previous_path(path))
    os.replace(tmp, path)
    fsync_dir(path.parent)


def read_npz_newest(path, on_refused=None, check=None) -> tuple[dict, dict, Path] | None:
    """(state, manifest, file) of the newest intact one of ``path`` and its previous
    one; None if neither exists. ``check(state, file)``: raises CorruptFile for one that
    is intact but not of use (another buffer's dims). A refused one goes to
    ``on_refused(CorruptFile)``; when every existing one is refused, the last CorruptFile
    is raised."""
    refused = None
    for candidate in (Path(path), previous_path(path)):
        if not candidate.exists():
            continue
        try:
            state, manifest = read_npz(candidate)
            if check is not None:
                check(state, candidate)
        except CorruptFile as exc:
            refused = exc
            if on_refused is not None:
                on_refused(exc)
            continue
        return state, manifest, candidate
    if refused is not None:
        raise refused
    return None
