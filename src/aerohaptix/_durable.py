"""Crash-safe files: whole files written beside and renamed, fsynced appends, the repair of a torn last line.

Every writer of a whole file (logs, tables, models, reports, figures) goes through
:func:`replacing` (or :func:`replace_text`): it writes a temporary file in the same
folder and renames it over the final name only when the write succeeded, so a full
disk or a crash never leaves half a file under the final name, and a failure
removes the temporary file; the error names the final file.  :func:`check_writable`
finds an output that cannot be written before a command does its work.

A runner appends one line per finished item and fsyncs it before the next item
starts, so ``kill -9`` loses at most the item in progress.  A crash in the
middle of a write leaves a last line without its newline: :func:`repair_torn_tail`
moves those bytes to ``<file>.torn`` (fsynced, nothing deleted) and cuts them off,
so the file reads cleanly and the item is played again.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["append_line", "check_writable", "cut_torn_tail", "lock_file", "repair_torn_tail", "replacing",
           "replace_text", "torn_path"]


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc) or type(exc).__name__


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # some file systems cannot open a folder for fsync
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def _temp_beside(p: Path) -> Path:
    """A new empty file in ``p``'s folder (mode from the umask), with ``p``'s suffix (formats go by it)."""
    for _ in range(100):
        tmp = p.with_name(f".{p.stem}.tmp-{secrets.token_hex(4)}{p.suffix}")
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{p}: no free temporary name beside it")  # pragma: no cover


def check_writable(*paths: str | os.PathLike[str], what: str = "output") -> None:
    """Raise ``OSError`` naming the first of ``paths`` that cannot be written (call it before any work).

    A path is a file to write or a folder to write into (an existing folder is
    probed inside).  A file is created in (and removed from) the nearest folder that
    exists, so a read-only folder or file system, or a "folder" that is a file, is
    found now and not after a flight; nothing else is left behind.
    """
    for path in paths:
        p = Path(path)
        folder = p if p.is_dir() else p.parent
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
        try:
            if not folder.is_dir():
                raise NotADirectoryError(f"{folder} is not a folder")
            _temp_beside(folder / p.name).unlink()
        except OSError as exc:
            raise OSError(f"{p}: cannot write the {what} there ({_why(exc)})") from None


@contextlib.contextmanager
def replacing(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write; on success it is fsynced and renamed to ``path``.

    On any failure the temporary file is removed and ``path`` is left as it was;
    an ``OSError`` (a full disk, a read-only folder) is raised again naming ``path``.
    """
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = _temp_beside(p)
    except OSError as exc:
        raise OSError(f"{p}: cannot write ({_why(exc)})") from None
    try:
        yield tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, p)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not str(exc).startswith(str(p)):
            raise OSError(f"{p}: cannot write ({_why(exc)})") from exc
        raise
    _fsync_dir(p.parent)


def replace_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> Path:
    """``Path.write_text`` through :func:`replacing`: never half a file under ``path``."""
    p = Path(path)
    with replacing(p) as tmp:
        tmp.write_text(text, encoding=encoding)
    return p


def torn_path(path: str | os.PathLike[str]) -> Path:
    """Where :func:`repair_torn_tail` keeps a cut-off last line: ``<path>.torn`` beside it."""
    p = Path(path)
    return p.with_name(p.name + ".torn")


def append_line(path: str | os.PathLike[str], line: str) -> None:
    """Append ``line`` and a newline to ``path`` in one write, then fsync the file (and a new file's folder)."""
    p = Path(path)
    if "\n" in line:
        raise ValueError(f"{p}: a journal line must not contain a newline")
    new = not p.exists()
    data = (line + "\n").encode("utf-8")
    fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        written = os.write(fd, data)
        while written < len(data):
            written += os.write(fd, data[written:])
        os.fsync(fd)
    finally:
        os.close(fd)
    if new:
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def lock_file(fh: Any) -> None:
    """An exclusive advisory lock on the open file ``fh`` until it is closed (POSIX; elsewhere nothing)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        return
    fcntl.flock(fh.fileno(), fcntl.LOCK_EX)


def cut_torn_tail(fh: Any, path: str | os.PathLike[str]) -> bytes | None:
    """If the file open in ``fh`` (binary, read-write) does not end in a newline, move its last line out.

    The line-per-record files here end with a newline, so a last line without one
    was torn by a crash (or edited by hand). Its bytes are appended to
    :func:`torn_path` and fsynced before the file is truncated (nothing is deleted),
    so the next record cannot be glued onto it. Returns the moved bytes, or
    ``None`` when the file was whole.
    """
    fh.seek(0, os.SEEK_END)
    size = fh.tell()
    if size == 0:
        return None
    fh.seek(size - 1)
    if fh.read(1) == b"\n":
        return None
    fh.seek(0)
    data = fh.read()
    cut = data.rfind(b"\n") + 1
    with open(torn_path(path), "ab") as keep:
        keep.write(data[cut:] + b"\n")
        keep.flush()
        os.fsync(keep.fileno())
    fh.truncate(cut)
    fh.flush()
    os.fsync(fh.fileno())
    return data[cut:]


def repair_torn_tail(path: str | os.PathLike[str], what: str = "that item will be played again", *,
                     lock: bool = False) -> bool:
    """Move a last line without its newline to :func:`torn_path`, then cut it off; True if one was found.

    ``lock``: hold the file's lock meanwhile (a file that another process may be
    appending to).  A warning names both files and ``what`` happens next.
    """
    p = Path(path)
    with open(p, "rb+") as fh:
        if lock:
            lock_file(fh)
        torn = cut_torn_tail(fh, p)
    if torn is None:
        return False
    warnings.warn(f"{p}: last line {torn[:80]!r} was incomplete (a crash?); moved it "
                  f"to {torn_path(p)} and {what}", RuntimeWarning, stacklevel=3)
    return True
