"""Message authentication within one run: a per-run key and a keyed MAC on every message
that changes state (transitions, priorities, policy, flow, SampleBatch requests and
responses).

No ROS import: the functions read and fill the attributes of message objects the caller
passes in (rclpy classes in the nodes, plain objects in unit tests).

- **The key**: 32 random bytes made by ``train`` at start in ``OUT/run.key`` (mode 0600,
  hex), reused by ``--resume``. Children find it through ``$RPE_RUN_KEY_FILE`` (a path,
  never the key, and never in argv); a node started by hand takes the ``key_file``
  parameter or the same variable. No key: the node signs nothing and checks nothing (an
  unkeyed run, as before); ``key_file:=none`` (``NO_KEY``) makes a node unkeyed even
  where the variable is set.
- **The MAC**: keyed BLAKE2b-256 over the run id, the message type and every field but
  ``header`` and ``mac``, each with its name and length (so no two messages encode alike).
  Among the fields are ``auth_sender`` (the signer's node name), ``auth_epoch`` (one more
  with each signer process: ``next_epoch``) and ``auth_seq`` (one more per message signed): a message of
  another run, another type, a forged sender or a tampered field does not verify.
  ``compute_mac_walking`` defines the bytes; ``compute_mac`` gives the same through an
  encoder built once per message class (``mac_encoding``).
- **Replays**: ``Freshness`` accepts from each sender only a newer ``auth_seq`` within a
  known epoch, or an epoch newer than every one seen, so an old message sent again is
  refused. A SampleBatch response is bound to its request's MAC. Epochs come from a
  counter kept beside the key (``OUT/run.epoch``), never from the wall clock: a clock
  stepped back would make a restarted sender older than the process it replaces, and
  refused for ever.
- **Refusals** are counted (``Authenticator.unauthenticated``) and the message is ignored.
"""
from __future__ import annotations

import array
import errno
import fcntl
import hashlib
import hmac
import os
import secrets
import stat
import struct
import time
from pathlib import Path

from ..integrity import fsync_dir, write_durably
from ..reasons import bounded
from .mac_encoding import MessageEncoder, Parts

KEY_ENV = 'RPE_RUN_KEY_FILE'
KEY_FILE = 'run.key'
NO_KEY = 'none'   # a key_file value: unkeyed, $RPE_RUN_KEY_FILE ignored
EPOCH_FILE = 'run.epoch'   # beside the key: the last signer epoch given out in this run
KEY_BYTES = 32
MAC_BYTES = 32
SKIPPED_FIELDS = frozenset({'header', 'mac'})
PERSON = b'rpe-ros-mac-v1'   # BLAKE2b personalisation: the format's version
KNOWN_EPOCHS = 8        # epochs remembered per sender (two live processes of one name...)


class AuthError(ValueError):
    """A message that does not verify; ``reason`` is a short key for statistics."""

    def __init__(self, reason: str, detail: str):
        detail = bounded(detail)
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


# ------------------------------------------------------------------------ the key
def make_key_file(out) -> Path:
    """``OUT/run.key``: made (mode 0600) when missing, else the run's own, checked. A new
    key's directory is fsynced too, so the key survives a power cut with its run."""
    path = Path(out) / KEY_FILE
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    except FileExistsError:
        load_key(path)          # a resumed run: its key must still be sound
        return path
    with os.fdopen(fd, 'w') as fh:
        fh.write(secrets.token_hex(KEY_BYTES) + '\n')
        fh.flush()
        os.fsync(fh.fileno())
    fsync_dir(path.parent)
    return path


def load_key(path) -> bytes:
    """The key in ``path``; ValueError (one line) when it is unreadable, malformed, a
    symbolic link, not a regular file, not owned by this user, or readable by others than
    its owner. What is checked is what is read: one descriptor, opened without following
    a link, is checked (fstat) and read."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f'key file {path}: a symbolic link (give the file itself)') \
                from None
        raise ValueError(f'key file {path}: {exc.strerror or exc}') from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f'key file {path}: not a regular file')
        if info.st_uid != os.geteuid():
            raise ValueError(f'key file {path}: owned by uid {info.st_uid}, not by this '
                             f'user ({os.geteuid()})')
        if info.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ValueError(f'key file {path}: mode {stat.S_IMODE(info.st_mode):04o}, '
                             'must be 0600 (readable by its owner only)')
        raw = os.read(fd, 4 * KEY_BYTES + 1)   # a key: 2 * KEY_BYTES hex digits, a newline
    except OSError as exc:
        raise ValueError(f'key file {path}: {exc.strerror or exc}') from None
    finally:
        os.close(fd)
    try:
        key = bytes.fromhex(raw.decode('ascii').strip()) if len(raw) <= 4 * KEY_BYTES \
            else b''
    except ValueError:     # UnicodeDecodeError included
        key = b''
    if len(key) != KEY_BYTES:
        raise ValueError(f'key file {path}: expected {2 * KEY_BYTES} hex digits')
    return key


def key_file_from(parameter: str = '') -> str:
    """The key file a node uses: its ``key_file`` parameter, else ``$RPE_RUN_KEY_FILE``
    ('' = none: an unkeyed node). ``NO_KEY`` says unkeyed outright, whatever the
    environment holds (``train --no-key``'s children)."""
    if parameter == NO_KEY:
        return ''
    return parameter or os.environ.get(KEY_ENV, '')


def next_epoch(directory) -> int:
    """The next signer epoch of the run whose key is in ``directory``: one more than the
    last one given out, kept in ``directory/run.epoch`` (written durably before it is
    used, under an exclusive lock, so processes starting at once get distinct epochs and
    a restarted one always gets a larger epoch, whatever the wall clock says).
    ValueError (one line) when the counter cannot be kept."""
    directory = Path(directory)
    path = directory / EPOCH_FILE
    try:
        lock = os.open(directory / f'.{EPOCH_FILE}.lock',
                       os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o600)
    except OSError as exc:
        raise ValueError(f'epoch counter {path}: {exc.strerror or exc}') from None
    try:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            text = path.read_text().strip()
        except FileNotFoundError:
            text = '0'
        if not text.isdigit() or len(text) > 19:
            raise ValueError(f'epoch counter {path}: {text[:40]!r} is not a count; remove '
                             'the file only when no process of the run is alive')
        epoch = int(text) + 1
        write_durably(path, lambda tmp: Path(tmp).write_text(f'{epoch}\n'))
        return epoch
    except OSError as exc:
        raise ValueError(f'epoch counter {path}: {exc.strerror or exc}') from None
    finally:
        os.close(lock)     # drops the lock


# ------------------------------------------------------------------------ the MAC
def _fields(msg) -> list[tuple[str, str]]:
    """(name, type) of each field: an rclpy message's in definition order, a plain
    object's attributes sorted (type unknown)."""
    types = getattr(msg, 'get_fields_and_field_types', None)
    if types is not None:
        return list(types().items())
    return [(name, '') for name in sorted(vars(msg))]


def _encode(h, value, kind: str = '') -> None:
    """Feed one field value into ``h``, typed and length-prefixed."""
    if isinstance(value, str):
        data = value.encode('utf-8')
        h.update(b's%d:' % len(data))
        h.update(data)
    elif isinstance(value, (bool, int)):
        h.update(b'i%d;' % int(value))
    elif isinstance(value, float):
        # a float32 field holds any Python float until it is serialized: encode it as the
        # wire will carry it, so the receiver's copy verifies
        h.update(b'f' + struct.pack('<f', value) if kind == 'float' else
                 b'd' + struct.pack('<d', value))
    elif isinstance(value, (bytes, bytearray, memoryview, array.array)):
        data = memoryview(value).cast('B')
        h.update(b'b%d:' % data.nbytes)
        h.update(data)
    elif hasattr(value, 'tobytes') and hasattr(value, 'dtype'):   # a numpy array
        data = value.tobytes()
        h.update(b'n' + str(value.dtype).encode() + b'%d:' % len(data))
        h.update(data)
    elif isinstance(value, (list, tuple)):
        h.update(b'l%d:' % len(value))
        for item in value:
            _encode(h, item)
    elif hasattr(value, 'get_fields_and_field_types') or hasattr(value, '__dict__'):
        h.update(b'm')
        for name, kind in _fields(value):
            h.update(name.encode() + b'=')
            _encode(h, getattr(value, name), kind)
    else:
        raise TypeError(f'cannot authenticate a field of type {type(value).__name__}')


def compute_mac_walking(key: bytes, run_id: str, msg, context: bytes = b'') -> bytes:
    """``compute_mac`` by walking ``msg`` field by field: the definition of the format,
    used for objects that are not rclpy messages (and to check the fast path)."""
    h = hashlib.blake2b(key=key, digest_size=MAC_BYTES, person=PERSON)
    _encode(h, run_id)
    _encode(h, type(msg).__name__)
    _encode(h, bytes(context))
    for name, kind in _fields(msg):
        if name not in SKIPPED_FIELDS:
            h.update(name.encode() + b'=')
            _encode(h, getattr(msg, name), kind)
    return h.digest()


def compute_mac(key: bytes, run_id: str, msg, context: bytes = b'') -> bytes:
    """The MAC of ``msg`` in run ``run_id``; ``context``: bytes it is bound to besides its
    fields (a response: its request's MAC). An rclpy message goes through its class's
    cached encoder (``mac_encoding.MessageEncoder``: the same bytes as
    ``compute_mac_walking``, several times faster)."""
    cls = type(msg)
    encoder = _ENCODERS.get(cls)
    if encoder is None and hasattr(cls, 'get_fields_and_field_types'):
        encoder = _ENCODERS.setdefault(cls, MessageEncoder(cls, SKIPPED_FIELDS, _encode))
    if encoder is None or type(run_id) is not str:
        return compute_mac_walking(key, run_id, msg, context)
    run, context = run_id.encode('utf-8'), bytes(context)
    parts = Parts((b's%d:%b' % (len(run), run), encoder.type_name,
                   b'b%d:%b' % (len(context), context)))
    encoder.encode(parts, msg)
    if not parts.large:
        return hashlib.blake2b(b''.join(parts), key=key, digest_size=MAC_BYTES,
                               person=PERSON).digest()
    h = hashlib.blake2b(key=key, digest_size=MAC_BYTES, person=PERSON)
    for part in parts:
        h.update(part)
    return h.digest()


_ENCODERS: dict = {}


def mac_of(msg) -> bytes:
    return bytes(memoryview(msg.mac).cast('B')) if len(msg.mac) else b''


class Freshness:
    """Refuses a message sent again: per sender, ``auth_seq`` must grow within an epoch
    it knows, and an epoch it does not know must be newer than all it knows."""

    def __init__(self):
        self.seen: dict[str, dict[int, int]] = {}

    def check(self, sender: str, epoch: int, seq: int) -> str | None:
        """None (and remembered) if fresh, else why not."""
        epochs = self.seen.setdefault(sender, {})
        last = epochs.get(epoch)
        if last is not None:
            if seq <= last:
                return f'{sender}: message {seq} of epoch {epoch} again (last {last})'
        elif epochs and epoch < max(epochs):
            return f'{sender}: epoch {epoch} is older than {max(epochs)}'
        epochs[epoch] = seq
        if len(epochs) > KNOWN_EPOCHS:
            del epochs[min(epochs)]
        return None


class Authenticator:
    """Signs what a node sends and checks what it receives, with the run's key.

    ``key`` None: an unkeyed node, which signs nothing (``mac`` empty) and accepts
    everything. ``sender``: this node's name, put on what it signs."""

    def __init__(self, key: bytes | None, run_id: str, sender: str,
                 epoch: int | None = None):
        self.key, self.run_id, self.sender = key, run_id, sender
        # None: from the clock, for a signer alone (a test, a tool); the run's nodes take
        # theirs from the run's counter (from_key_file)
        self.epoch = int(epoch) if epoch is not None else time.time_ns() & (2**63 - 1)
        self.seq = 0
        self.freshness = Freshness()
        self.unauthenticated = 0
        self.last_refusal = ''

    @classmethod
    def from_key_file(cls, key_file: str, run_id: str, sender: str) -> 'Authenticator':
        """From a node's ``key_file`` parameter (or ``$RPE_RUN_KEY_FILE``); unkeyed
        without either. Keyed, its epoch is the run's next (``next_epoch``, beside the
        key). A bad key file or counter raises ValueError (the node exits 2)."""
        path = key_file_from(key_file)
        if not path:
            return cls(None, run_id, sender)
        key = load_key(path)
        return cls(key, run_id, sender, epoch=next_epoch(Path(path).parent))

    @property
    def keyed(self) -> bool:
        return self.key is not None

    # ---------------------------------------------------------------- sending
    def sign(self, msg):
        """Stamp ``msg`` with this sender, epoch and the next seq, and its MAC."""
        if self.key is None:
            return msg
        self.seq += 1
        msg.auth_sender, msg.auth_epoch, msg.auth_seq = self.sender, self.epoch, self.seq
        msg.mac = array.array('B', compute_mac(self.key, self.run_id, msg))
        return msg

    def sign_response(self, response, request):
        """A SampleBatch response, bound to the request it answers."""
        if self.key is not None:
            response.mac = array.array('B', compute_mac(self.key, self.run_id, response,
                                                        mac_of(request)))
        return response

    # ---------------------------------------------------------------- receiving
    def check(self, msg, sender_name: str | None = None, sender: str | None = None,
              *, again: bool = False) -> str | None:
        """None when ``msg`` may be used; else why not (counted). ``sender_name``: the
        last name the signer must have ('learner' for a policy, ...); ``sender``: its
        full name (a sim's transitions: their ``sim_id``). ``again``: the caller took a
        message with this very stamp before (a latched message delivered anew): its MAC
        and sender are checked all the same, only its freshness is not (the stamp is in
        clear, so a forgery can carry it too)."""
        if self.key is None:
            return None
        why = self._why(msg, sender_name, sender, again)
        if why is not None:
            self.refused(why)
        return why

    def check_response(self, response, request) -> str | None:
        if self.key is None:
            return None
        mac = mac_of(response)
        if not mac:
            why = 'unsigned response'
        elif not hmac.compare_digest(mac, compute_mac(self.key, self.run_id, response,
                                                      mac_of(request))):
            why = 'response MAC mismatch (not the replay\'s answer to this request)'
        else:
            return None
        self.refused(why)
        return why

    def refused(self, why: str) -> None:
        self.unauthenticated += 1
        self.last_refusal = bounded(why)

    def _why(self, msg, sender_name: str | None, sender_id: str | None,
             again: bool = False) -> str | None:
        mac = mac_of(msg)
        if not mac:
            return 'unsigned message'
        if not hmac.compare_digest(mac, compute_mac(self.key, self.run_id, msg)):
            return 'MAC mismatch (forged, tampered, or of another run)'
        sender = str(msg.auth_sender)
        if sender_name is not None and sender.rsplit('/', 1)[-1] != sender_name:
            return f'signed by {sender!r}, only the {sender_name} may send this'
        if sender_id is not None and sender != sender_id:
            return f'signed by {sender!r}, not by {sender_id!r}'
        if again:
            return None
        return self.freshness.check(f'{type(msg).__name__}:{sender}', int(msg.auth_epoch),
                                    int(msg.auth_seq))
