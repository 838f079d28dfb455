"""Owned files: a temporary directory or a registry names the process that owns it, and
whatever a dead owner left behind is reclaimed by the next run.

An owner is a process identity that a reused pid cannot fake: ``{"pid": P, "start": S}``,
``S`` the process's start time since boot in clock ticks (field 22 of ``/proc/P/stat``;
None where there is no ``/proc``, then the pid alone is compared). The owner is alive when
that pid exists, is not a zombie, and started at ``S``.

- :func:`owned_tempdir` makes a temporary directory holding :data:`OWNER_FILE` (the
  owner record, written atomically); the owner removes the directory when done.
  :func:`reclaim_tempdirs` removes the directories of a prefix whose owner is dead: the
  ones a ``kill -9``, a power cut or a crash of the interpreter left. A directory without
  an owner record (being created, or made by an older version) and one marked
  ``keep`` (:func:`keep_tempdir`: logs kept for a failure's diagnosis) are left alone.
- :func:`owner_alive` judges any record that holds ``pid`` and ``start`` (the
  ``fleet launch`` registry).
"""
from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Mapping

__all__ = ["OWNER_FILE", "start_ticks", "me", "owner_alive", "owned_tempdir",
           "keep_tempdir", "reclaim_tempdirs"]

#: The owner record inside an owned temporary directory.
OWNER_FILE = ".owner.json"


def _stat_fields(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{int(pid)}/stat", "rb") as fh:
            text = fh.read().decode("ascii", "replace")
    except OSError:
        return None
    # "pid (comm) state ppid ...": comm may hold spaces and parentheses
    return text[text.rfind(")") + 2:].split()


def start_ticks(pid: int) -> int | None:
    """Process ``pid``'s start time since boot, clock ticks (None: unknown or gone)."""
    f = _stat_fields(pid)
    if f is None or len(f) < 20:
        return None
    try:
        return int(f[19])        # field 22 of the man page; f[0] is field 3 (state)
    except ValueError:
        return None


def me() -> dict:
    """This process as an owner record: ``{"pid": .., "start": ..}``."""
    pid = os.getpid()
    return {"pid": pid, "start": start_ticks(pid)}


def owner_alive(record: Mapping) -> bool:
    """Whether the process a record names (``pid``, optional ``start``) is still that
    process and still running. A record without a valid pid is a dead owner's."""
    try:
        pid = int(record.get("pid", -1))
    except (TypeError, ValueError):
        return False
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass                     # someone else's process: alive, and not ours to judge
    fields = _stat_fields(pid)
    if fields is None:
        return not os.path.isdir("/proc")     # no /proc: the pid is all we know
    if fields[0] == "Z":
        return False
    want = record.get("start")
    if want is None:
        return True
    return start_ticks(pid) == want


def _write_owner(d: Path, record: dict) -> None:
    tmp = d / (OWNER_FILE + ".tmp")
    tmp.write_text(json.dumps(record))
    os.replace(tmp, d / OWNER_FILE)


def owned_tempdir(prefix: str, dir: str | os.PathLike | None = None) -> Path:
    """A new temporary directory (``tempfile.mkdtemp``) with this process as its owner."""
    d = Path(tempfile.mkdtemp(prefix=prefix, dir=dir))
    _write_owner(d, me())
    return d


def keep_tempdir(d: str | os.PathLike) -> None:
    """Mark an owned directory as kept: :func:`reclaim_tempdirs` will not remove it."""
    d = Path(d)
    if d.is_dir():
        rec = me()
        rec["keep"] = True
        try:
            _write_owner(d, rec)
        except OSError:
            pass


def reclaim_tempdirs(prefix: str, dir: str | os.PathLike | None = None) -> list[Path]:
    """Remove the directories ``<dir>/<prefix>*`` whose owner is dead (``dir``: the
    temporary directory); returns the ones removed."""
    base = Path(dir) if dir is not None else Path(tempfile.gettempdir())
    out = []
    try:
        candidates = list(base.glob(prefix + "*"))
    except OSError:
        return out
    for d in candidates:
        try:
            rec = json.loads((d / OWNER_FILE).read_text())
        except (OSError, ValueError):
            continue                # being made, or not ours to judge
        if not isinstance(rec, dict) or rec.get("keep") or owner_alive(rec):
            continue
        shutil.rmtree(d, ignore_errors=True)
        if not d.exists():
            out.append(d)
    return out
