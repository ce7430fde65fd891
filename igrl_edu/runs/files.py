"""Files that are never half-written, and JSON read back with one-line errors.

Every file is written to a new temporary file of a random name and renamed (``atomic``): an interrupted write leaves
the old file or none, never half of one. ``signals_ignored`` keeps a second Ctrl-C from
breaking a save in the middle of several files. Reading (``read_json``) fails with a
``RecordError`` whose one line names the file and what was expected.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import tempfile
import threading
from typing import BinaryIO, Callable


#: The signals that stop a command after it saved what finished: Ctrl-C, ``kill``/``timeout``/a
#: scheduler, a closed terminal (there is no SIGHUP on Windows).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


class RecordError(ValueError):
    """A saved file that cannot be used; the message names it and what was expected."""


def atomic(path: str, write: Callable[[BinaryIO], None]) -> None:
    """``write(file)`` into a new temporary file beside ``path``, then rename it to ``path``: a reader
    never sees a half-written file.

    The temporary file is made by ``tempfile.mkstemp`` (a random name, created with O_EXCL, so a
    file or symlink planted in the folder is never opened nor followed) and written through its
    descriptor; the rename replaces ``path`` itself, a symlink there included, never what it points to.
    """
    folder, name = os.path.split(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600, as open() would have made it
        os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.remove(tmp)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path: str, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    atomic(path, lambda f: f.write(text.encode("utf-8")))


def json_safe(obj):
    """``obj`` with every NaN and infinity as None: JSON has no such numbers (``JSON.parse``, jq and
    most readers outside Python refuse Python's bare ``NaN``), and null is what they write for them."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_json(path: str, obj) -> None:
    """Write ``obj`` as strict JSON to ``path`` atomically (NaN and infinities as null: ``json_safe``)."""
    write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False))


def read_json(path: str, what: str) -> dict:
    """The JSON object in ``path``; a ``RecordError`` naming ``what`` was expected otherwise."""
    if not os.path.isfile(path):
        raise RecordError(f"{path!r} not found; expected {what}")
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except UnicodeDecodeError:
        raise RecordError(f"{path!r} is not a text file; expected {what}") from None
    except OSError as err:
        raise RecordError(f"cannot read {path!r} ({err.strerror}); expected {what}") from err
    if not text.strip():
        raise RecordError(f"{path!r} is empty; expected {what}")
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as err:
        raise RecordError(f"{path!r} is not valid JSON ({err.msg} at line {err.lineno}, column {err.colno}); "
                          f"expected {what}") from None
    if not isinstance(obj, dict):
        raise RecordError(f"{path!r} holds a JSON {type(obj).__name__}, not an object; expected {what}")
    return obj


@contextlib.contextmanager
def signals_ignored(signums=STOP_SIGNALS):
    """Ignore these signals inside the block (main thread only; elsewhere a no-op).

    Used while saving or stopping, so that a second Ctrl-C cannot break the clean-up, and while
    starting a worker process, which inherits the ignored SIGINT from its first instruction.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in signums}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
