"""Durable per-chunk checkpoints of a sweep: a killed run resumes where it stopped (issue 10 item 3).

A checkpoint is a text file of JSON lines: a header with the run's *fingerprint* (every
argument that shapes the answer, the package version and the chunk layout), then one line
per finished chunk (its index and its results, floats written as their shortest repr, which
reads back as the same float). Each chunk line is appended, flushed and fsync'ed before the
sweep moves on, so a run killed at any moment (SIGKILL, power loss) loses at most the chunks
in flight; a torn last line is cut off when the file is reopened. A checkpoint written for
other arguments is refused with a one-line error naming the first difference, never mixed in.

A chunk line that cannot be written (disk full, the file size limit) is cut off again, so
the file holds exactly the chunks recorded before, and `CheckpointWriteError` (an OSError)
says so; the same call resumes from it once there is room.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "pvtol_design sweep checkpoint 1"
#: The arrays a chunk of `basin` / `montecarlo` stores.
SWEEP_KEYS: tuple[str, ...] = ("outcome", "t_end", "final_state", "metrics")


class CheckpointWriteError(OSError):
    """A chunk could not be appended to a checkpoint; the file keeps the chunks before it.

    Attributes
    ----------
    path : Path
        The checkpoint.
    kept : int
        Number of chunks on disk (intact: the failed line was cut off again).
    reason : str
        Why the write failed (the OSError's strerror, e.g. "No space left on device").
    """

    def __init__(self, path: Path, kept: int, cause: OSError) -> None:
        self.path, self.kept = Path(path), int(kept)
        self.reason = cause.strerror or str(cause) or type(cause).__name__
        super().__init__(cause.errno, f"could not append a chunk to the checkpoint {self.path}: {self.reason} "
                         f"({self.kept} finished chunk(s) kept; the same call resumes from them)")

    def __str__(self) -> str:
        return self.args[1]


def _jsonable(value: Any) -> Any:
    """`value` as JSON data that compares equal exactly when the values are equal: floats at full
    precision (never numpy's 8-digit repr), dataclasses field by field."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"type": type(value).__name__,
                **{f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer, int, bool, str)) or value is None:
        return value.item() if isinstance(value, np.generic) else value
    return repr(value)


def fingerprint(**fields: Any) -> dict:
    """The header fields of a checkpoint: `fields` made JSON-comparable, plus the package version."""
    from pvtol_design import __version__

    return _jsonable({**fields, "package_version": __version__})


def _difference(theirs: dict, ours: dict, prefix: str = "") -> str | None:
    """The first field that differs, named (dotted into nested fields), with both values."""
    for key in list(ours) + [k for k in theirs if k not in ours]:  # the caller's own fields first
        there, here = theirs.get(key), ours.get(key)
        if there != here:
            if isinstance(there, dict) and isinstance(here, dict):
                inner = _difference(there, here, f"{prefix}{key}.")
                if inner:
                    return inner
            return f"{prefix}{key} {json.dumps(there)} there, {json.dumps(here)} here"
    return None


class Checkpoint:
    """Append-only record of the finished chunks of one sweep.

    Parameters
    ----------
    path : path-like
        The file; created (atomically, header first) if missing, else resumed.
    fields : dict
        `fingerprint` of the run. A file with another fingerprint raises ValueError.
    keys : tuple of str
        The arrays each chunk stores (default `SWEEP_KEYS`); `record` reads them from a
        result's attributes or, for a mapping, its items (None is stored as null).

    Attributes
    ----------
    finished : dict of int to dict
        Chunk index -> its stored arrays, by key.
    """

    def __init__(self, path, fields: dict, keys: tuple[str, ...] = SWEEP_KEYS) -> None:
        self.path = Path(path)
        self.keys = tuple(keys)
        self.finished: dict[int, dict[str, np.ndarray | None]] = {}
        self._recorded = 0  # chunks appended by this object
        if self.path.exists():
            self._resume(fields)
        else:
            self._create(fields)

    def _create(self, fields: dict) -> None:
        directory = self.path.parent
        if not directory.is_dir():
            raise ValueError(f"checkpoint {self.path}: directory {str(directory)!r} does not exist")
        try:
            fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{self.path.name}.", suffix=".tmp")
        except OSError as exc:  # /proc, a read-only mount, no permission
            raise ValueError(f"checkpoint {self.path}: cannot create a file in {str(directory)!r}: "
                             f"{exc.strerror or exc}") from None
        try:
            _write_all(fd, (json.dumps({"format": FORMAT, "fingerprint": fields}) + "\n").encode())
            os.close(fd)
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)  # the usual permissions, not mkstemp's 0600
            os.replace(tmp, self.path)
        except BaseException as exc:
            with contextlib.suppress(OSError):
                os.close(fd)
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            if isinstance(exc, OSError):
                raise CheckpointWriteError(self.path, 0, exc) from None
            raise

    def _resume(self, fields: dict) -> None:
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        complete = lines[:-1]  # the last piece is empty, or a line torn by a kill
        try:
            header = json.loads(complete[0]) if complete else None
        except ValueError:
            header = None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise ValueError(f"checkpoint {self.path} is not a pvtol_design sweep checkpoint")
        difference = _difference(header.get("fingerprint", {}), fields)
        if difference:
            raise ValueError(f"checkpoint {self.path} was written for a different run: {difference}")
        good = len(complete[0]) + 1
        for line in complete[1:]:
            try:
                entry = json.loads(line)
            except ValueError:
                break
            self.finished[int(entry["chunk"])] = {
                key: None if entry.get(key) is None else np.asarray(entry[key], dtype=float)
                for key in self.keys
            }
            good += len(line) + 1
        if good < len(data):  # cut a torn line off, so that the next append starts clean
            with open(self.path, "r+b") as handle:
                handle.truncate(good)
                handle.flush()
                os.fsync(handle.fileno())

    def record(self, index: int, result) -> None:
        """Append chunk `index`'s results durably (flush and fsync)."""
        entry: dict[str, Any] = {"chunk": int(index)}
        for key in self.keys:
            value = result[key] if isinstance(result, dict) else getattr(result, key)
            if value is None:
                entry[key] = None
            elif key == "outcome":  # class codes, as integers
                entry[key] = np.asarray(value).astype(int).tolist()
            else:
                entry[key] = np.asarray(value, dtype=float).tolist()
        data = (json.dumps(entry) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        try:
            size = os.fstat(fd).st_size
            try:
                _write_all(fd, data)
            except OSError as exc:  # disk full, file size limit: cut the torn line off again
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, size)
                    os.fsync(fd)
                raise CheckpointWriteError(self.path, len(self.finished) + self._recorded, exc) from None
        finally:
            os.close(fd)
        self._recorded += 1


def _write_all(fd: int, data: bytes) -> None:
    """Write every byte of `data` to `fd` (short writes continued) and fsync it."""
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


def digest(array) -> str:
    """A short hash of an array's values (for the fingerprint of a sweep's inputs)."""
    import hashlib

    return hashlib.sha256(np.ascontiguousarray(array, dtype=float).tobytes()).hexdigest()[:16]
