"""A store's files in a directory (local disk or a shared network filesystem).

An episode is built as its own directory under ``staging/<key>.<host>.<pid>.<random>/`` and, once
every file is written, renamed to ``episodes/<key>`` or ``failed/<key>``. A rename within one
filesystem is atomic, so a reader sees an episode whole or not at all, and a rename onto an existing
key fails, so a key is stored once. A writer killed mid-episode leaves only its staging directory,
which the next writer on that host removes. The store itself is built beside its path and renamed
into place, so many writers may create it at once.
"""

from __future__ import annotations

import errno
import os
import shutil
import socket
import uuid
from pathlib import Path

from zarr.storage import LocalStore

from doorpass.data.episode_io import directory_bytes, write_files
from doorpass.data.schema import STAGING, StoreError

_NO_SPACE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class StoreFullError(StoreError):
    """The disk (or a quota) ran out while writing; the episode being written was discarded."""


class LocalFiles:
    """The files of the store in directory ``path``."""

    fork_safe = True

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.location = str(path)

    def zarr_store(self) -> LocalStore:
        return LocalStore(self.path, read_only=True)

    def read(self, path: str) -> bytes | None:
        try:
            return (self.path / path).read_bytes()
        except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
            return None

    def read_range(self, path: str, offset: int, length: int) -> bytes:
        fd = os.open(self.path / path, os.O_RDONLY)
        try:
            return os.pread(fd, length, offset)
        finally:
            os.close(fd)

    def read_tail(self, path: str, length: int) -> bytes:
        fd = os.open(self.path / path, os.O_RDONLY)
        try:
            return os.pread(fd, length, os.fstat(fd).st_size - length)
        finally:
            os.close(fd)

    def committed(self, group: str) -> list[str]:
        with os.scandir(self.path / group) as entries:
            return [entry.name for entry in entries if entry.is_dir() and not entry.name.startswith(".")]

    def is_committed(self, group: str, key: str) -> bool:
        return (self.path / group / key).is_dir()

    def commit(self, group: str, key: str, files: dict[str, bytes]) -> bool:
        staging = self.path / STAGING / _staging_name(key)
        try:
            write_files(staging, files)
            committed = _rename_if_absent(staging, self.path / group / key)
        except OSError as error:
            shutil.rmtree(staging, ignore_errors=True)
            if error.errno in _NO_SPACE:
                message = f"no space left writing episode {key} to {self.location}: {error.strerror}"
                raise StoreFullError(message) from None
            raise StoreError(f"cannot write episode {key} to {self.location}: {error}") from None
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        if not committed:
            shutil.rmtree(staging, ignore_errors=True)
        return committed

    def stored_bytes(self) -> int:
        return directory_bytes(self.path)

    def check_creatable(self) -> None:
        path = self.path
        if path.exists() and not path.is_dir():
            raise StoreError(f"cannot create store at {path}: it exists and is not a directory")
        if path.is_dir() and any(path.iterdir()) and not (path / "zarr.json").is_file():
            raise StoreError(f"{path} exists, is not empty and is not a doorpass episode store")
        existing = path
        while not existing.exists():
            existing = existing.parent
        if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
            raise StoreError(f"cannot create store at {path}: {existing} is not a writable directory")

    def create(self, files: dict[str, bytes]) -> None:
        path = self.path
        if (path / "zarr.json").is_file():
            return  # another writer created it a moment ago
        self.check_creatable()
        building = path.parent / f".{path.name}.creating.{uuid.uuid4().hex[:8]}"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            write_files(building, files)
            if not _rename_if_absent(building, path):
                shutil.rmtree(building, ignore_errors=True)  # another process created it first
        except OSError as error:
            shutil.rmtree(building, ignore_errors=True)
            reason = error.strerror or str(error)
            raise StoreError(f"cannot create store at {path}: {reason}") from None

    def remove_abandoned(self) -> None:
        """Remove staged episodes of writers on this machine that died before committing."""
        host = socket.gethostname()
        with os.scandir(self.path / STAGING) as entries:
            for entry in entries:
                owner = _staging_owner(entry.name)
                if entry.is_dir() and owner is not None and owner[0] == host and not process_alive(owner[1]):
                    shutil.rmtree(entry.path, ignore_errors=True)


def _rename_if_absent(source: Path, target: Path) -> bool:
    """Rename directory ``source`` to ``target`` atomically; False if ``target`` already has content."""
    try:
        os.rename(source, target)
    except OSError as error:
        if error.errno in (errno.ENOTEMPTY, errno.EEXIST):
            return False
        raise
    return True


def _staging_name(key: str) -> str:
    """``<key>.<host>.<pid>.<random>``: the staging directory of this process for episode ``key``."""
    return f"{key}.{socket.gethostname()}.{os.getpid()}.{uuid.uuid4().hex[:8]}"


def _staging_owner(name: str) -> tuple[str, int] | None:
    """(host, pid) of the writer of staging directory ``name``, or ``None`` if it is not one of ours.

    Split from both ends: keys and the random part have no dots, a host name may have several.
    """
    key, _, rest = name.partition(".")
    parts = rest.rsplit(".", 2)
    if not key or len(parts) != 3 or not parts[0] or not parts[1].isdigit():
        return None
    return parts[0], int(parts[1])


def process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True
