"""Files written atomically: a temporary file in the destination directory, then a rename.

Every output file of the package (CSV, JSON, figures) goes through `atomic_open`, so a
failed run leaves no half-written file and never replaces a good file with a partial one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[Path]:
    """A temporary path next to `path` (ending in `suffix`) for a writer that wants a file
    name; renamed over `path` only if the block succeeds, removed if it raises.

    The file is created in the destination directory (``tempfile.mkstemp``), so the final
    ``os.replace`` is an atomic rename on the same file system: readers see either the old
    file or the complete new one, and a failure leaves `path` as it was (absent, or the
    previous good file). The new file gets the usual permissions (0666 minus the umask),
    not mkstemp's 0600.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file next to `path`; rename it over `path` only if the block succeeds
    (`atomic_path`), after flushing it to disk.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.
    mode : {"w", "wb"}
        Text (UTF-8, ``\\n`` line ends) or binary.

    Yields
    ------
    file object
        The open temporary file.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        text = {"encoding": "utf-8", "newline": "\n"} if mode == "w" else {}
        with open(tmp, mode, **text) as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write `text` to `path` atomically (see `atomic_open`); return `path` as a Path."""
    with atomic_open(path, "w") as handle:
        handle.write(text)
    return Path(path)
