"""Output files: checked before any work is done, written atomically.

A file is written under a temporary name in its own folder, then renamed over the
target, so a reader never sees half a file and an error leaves the old one in place.

Imports only the standard library: every stage may use it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

_UMASK = os.umask(0)
os.umask(_UMASK)


def output_path(path, allowed: tuple[str, ...], parameter: str = "path") -> Path:
    """Check the extension and that the folder exists and is writable; return a Path."""
    try:
        path = Path(os.fspath(path))
    except TypeError:
        raise ValueError(f"{parameter} must be a str or os.PathLike, got {path!r}") from None
    if path.suffix.lower() not in allowed:
        raise ValueError(f"{parameter} must end in one of {', '.join(allowed)}, got {str(path)!r}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{parameter}: folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise ValueError(f"{parameter}: {str(path)!r} is a folder")
    try:  # os.access answers yes to root even on read-only file systems: try it
        fd, probe = tempfile.mkstemp(prefix=".forestcl-", suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError:
        raise ValueError(f"{parameter}: folder {str(folder)!r} is not writable") from None
    return path


def write_atomic(files: dict[Path, bytes]) -> None:
    """Write every file under a temporary name first, then rename them all into place."""
    staged = []
    try:
        for path, data in files.items():
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
            staged.append((tmp, path))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give the usual mode
        for tmp, path in staged:
            os.replace(tmp, path)
    finally:
        for tmp, _ in staged:
            if os.path.exists(tmp):
                os.unlink(tmp)


def write_through(path: Path, write) -> None:
    """For writers that take a file name, not bytes: `write(name)` writes the file under a
    temporary name beside `path` (with its suffix), which is then renamed into place; nothing
    is left behind if it fails."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent or ".")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
