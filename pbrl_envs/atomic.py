"""Writing a file so that a kill or a crash leaves either its old content or the whole new one.

Every file pbrl_envs writes that a later run reads back (state files, result records, preference datasets,
video clips) goes through :func:`atomic_path`: the writer fills a temporary file next to the target, which
is then fsynced and renamed over it, and the directory is fsynced so that the rename survives a power loss.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path to write ``path``'s new content to; it replaces ``path`` when the block ends.

    The temporary file lies in ``path``'s folder (so the rename is atomic), is hidden, and ends with
    ``path``'s own suffix (``np.savez`` appends ``.npz`` to a name without it). The writer creates it, so
    it gets the permissions any new file of the user's gets. If the block raises, or writes nothing, the
    temporary file is removed and ``path`` is left as it was.

    Example:
        >>> import tempfile
        >>> target = Path(tempfile.mkdtemp()) / "record.json"
        >>> with atomic_path(target) as temporary:
        ...     _ = temporary.write_text("{}")
        >>> target.read_text(), sorted(p.name for p in target.parent.iterdir())
        ('{}', ['record.json'])
        >>> with atomic_path(target) as temporary:
        ...     _ = temporary.write_text("half")
        ...     raise RuntimeError("killed while writing")
        Traceback (most recent call last):
        RuntimeError: killed while writing
        >>> target.read_text(), sorted(p.name for p in target.parent.iterdir())
        ('{}', ['record.json'])
    """
    path = Path(path)
    temporary = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.part{path.suffix}")
    try:
        yield temporary
        if not temporary.exists():
            raise FileNotFoundError(f"nothing was written to {temporary} for {path}")
        with temporary.open("rb") as handle:
            os.fsync(handle.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)


def _fsync_directory(directory: Path) -> None:
    """Make a rename in ``directory`` durable (where the platform can open a directory)."""
    try:
        handle = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)
