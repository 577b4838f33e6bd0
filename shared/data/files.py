"""The files of one store, wherever they live: what :class:`~doorpass.data.store.EpisodeStore` needs
of a local directory (:mod:`doorpass.data.local_files`) or of object storage
(:mod:`doorpass.data.object_files`).

Paths are relative to the store's root and use ``/`` (``episodes/c0-e000007/zarr.json``). Each
backend keeps the store's promises its own way: a directory publishes an episode with one atomic
rename; object storage, which has no rename, with a completion record written after every chunk.
"""

from __future__ import annotations

import os
from typing import Protocol

from zarr.abc.store import Store

from doorpass.data.local_files import LocalFiles
from doorpass.data.location import is_object_url
from doorpass.data.object_files import ObjectFiles


class StoreFiles(Protocol):
    location: str
    """The store's path or ``s3://`` URL, as given (for messages)."""
    fork_safe: bool
    """Whether a forked child process can use the files (the object storage client cannot: its
    runtime's threads do not survive ``fork``)."""

    def zarr_store(self) -> Store:
        """A read-only zarr store over the files."""

    def read(self, path: str) -> bytes | None:
        """The whole file at ``path``, or ``None`` if there is none."""

    def read_range(self, path: str, offset: int, length: int) -> bytes:
        """``length`` bytes of the file at ``path`` from byte ``offset``."""

    def read_tail(self, path: str, length: int) -> bytes:
        """The last ``length`` bytes of the file at ``path``."""

    def committed(self, group: str) -> list[str]:
        """Keys of the episodes committed under ``group`` (``episodes`` or ``failed``), any order."""

    def is_committed(self, group: str, key: str) -> bool:
        """Whether episode ``key`` is committed under ``group``."""

    def commit(self, group: str, key: str, files: dict[str, bytes]) -> bool:
        """Publish the group ``files`` (path in the episode -> bytes) as ``group/key``, whole or not
        at all; False (nothing written) if ``key`` is committed already or being committed by a
        live writer. Raises :class:`~doorpass.data.schema.StoreError` with the store unchanged."""

    def stored_bytes(self) -> int:
        """Bytes of every file of the store."""

    def check_creatable(self) -> None:
        """Raise :class:`~doorpass.data.schema.StoreError` unless a store can be created here."""

    def create(self, files: dict[str, bytes]) -> None:
        """Create the store from the root group's ``files`` atomically; a store made by another
        writer meanwhile is kept as it is."""

    def remove_abandoned(self) -> None:
        """Remove what writers that died mid-commit left (never visible to readers)."""


def open_files(location: str | os.PathLike[str]) -> StoreFiles:
    """The backend for ``location``: object storage for ``s3://bucket/prefix``, else a directory."""
    if is_object_url(location):
        return ObjectFiles(str(location))
    return LocalFiles(location)
