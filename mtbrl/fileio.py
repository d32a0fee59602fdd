"""Atomic file writes: every file goes to a temporary name beside its target, renamed into place
with the mode the process's umask gives a new file; and the advisory lock of a folder's owner."""

from __future__ import annotations

import errno
import fcntl
import os
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from mtbrl.errors import BusyError, DataError, MtbrlError, StorageError

# What the environment, not the program, gets wrong: reported as one line, never a traceback.
STORAGE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES,
                  errno.EPERM}
_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask, read without changing it where Linux shows it (/proc), else set
    and restored under a lock."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def storage_error(path: str | Path, reason: str) -> StorageError:
    """A failed write (disk full, read-only, no permission) as one line naming `path`."""
    return StorageError(f"{path}: cannot write ({reason})")


def _storage_reason(exc: BaseException, folder: Path) -> str | None:
    """Why a write into `folder` failed, when the cause is the storage and not the program:
    an OS error of STORAGE_ERRNOS, or a full disk behind a library's own error (torch.save
    reports ENOSPC as a RuntimeError)."""
    if isinstance(exc, MtbrlError):
        return None
    if isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS:
        return exc.strerror or str(exc)
    try:
        fs = os.statvfs(folder)
    except OSError:
        return None
    return os.strerror(errno.ENOSPC) if fs.f_bavail * fs.f_frsize < 64 * 1024 else None


@contextmanager
def storage_errors(path: Path) -> Iterator[None]:
    """An OSError of the storage (full, read-only, too large, ...) in the block becomes one
    StorageError naming `path`; any other error passes unchanged."""
    try:
        yield
    except OSError as exc:
        if exc.errno in STORAGE_ERRNOS:
            raise storage_error(path, exc.strerror) from None
        raise


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it into place only if the block succeeds.
    The file gets the mode a plain `open(path, "w")` would (0666 less the umask), not the 0600
    of the temporary file. A failure of the storage is a StorageError naming `path`."""
    path = Path(path)
    with storage_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        os.close(fd)
    try:
        try:
            yield Path(tmp)
            os.chmod(tmp, 0o666 & ~current_umask())
            os.replace(tmp, path)
        except Exception as exc:  # noqa: BLE001 - re-raised unless the storage is the cause
            reason = _storage_reason(exc, path.parent)
            if reason:
                raise storage_error(path, reason) from None
            raise
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_atomic_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def read_parquet(path: str | Path, what: str, schema_only: bool = False):
    """A Parquet table (or only its schema), with one clear error for a missing or broken file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: {what} file does not exist")
    try:
        return pq.read_schema(path) if schema_only else pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise DataError(f"{path}: not a readable Parquet file (truncated or corrupt: {exc})") from None


def read_folder_table(path: str | Path, schema, what: str):
    """A results folder's table of `schema` as a DataFrame: no rows when the file is not there
    yet, and a DataError naming the first missing column when it is not such a table."""
    path = Path(path)
    if not path.exists():
        return schema.empty_table().to_pandas()
    table = read_parquet(path, what)
    missing = [c for c in schema.names if c not in table.column_names]
    if missing:
        raise DataError(f"{path}: missing column '{missing[0]}'; not an mtbrl {what} table")
    return table.select(schema.names).cast(schema).to_pandas()


@contextmanager
def exclusive_lock(path: str | Path, what: str) -> Iterator[None]:
    """Hold an exclusive advisory lock (flock) on `path` for the block, with this process's id
    in the file. The kernel drops the lock when the process dies, even by SIGKILL, so a crashed
    holder never blocks the next one. A live holder is a BusyError naming `what` and its pid."""
    path = Path(path)
    with storage_errors(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            raise BusyError(f"{what} is in use by another live process (pid {holder}; lock "
                            f"{path}); wait for it to finish or stop it first") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


def is_locked(path: str | Path) -> bool:
    """True while a live process holds `exclusive_lock(path)`."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False
