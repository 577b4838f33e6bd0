"""The episode store: a zarr v3 directory that many writers fill and trainers read while it grows.

Layout (``docs/store.md``): the root group's ``doorpass_store`` attribute holds the schema version
and per-step shapes; ``episodes/<key>`` are successful expert episodes (training data),
``failed/<key>`` failed ones, ``staging/`` episodes being written. A writer builds an episode as its
own group under ``staging/`` and renames the directory into ``episodes/`` or ``failed/`` when it is
whole: the rename is atomic, so a reader sees an episode whole or not at all, and a rename onto an
existing key fails, so an episode (named by collection seed and index) is never stored twice.
Episodes arrive packed (:mod:`doorpass.data.episode_io`: compressed where they were made), so
committing one is a few file writes. Readers list the episode directories on every call (no
consolidated metadata), so episodes added later appear.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import socket
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import zarr
from zarr.storage import LocalStore

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.data.episode_io import PackedEpisode, directory_bytes, pack_episode, read_episode_group, write_files
from doorpass.data.frames import FrameShards
from doorpass.data.schema import (
    EPISODES,
    FAILED,
    GROUPS,
    IMAGES,
    ROOT_ATTR,
    SCHEMA_VERSION,
    STAGING,
    StoreError,
    StoreMismatchError,
    StoreShapes,
    sort_keys,
)

Kind = Literal["success", "failed"]
_GROUP_OF_KIND: dict[str, str] = {"success": EPISODES, "failed": FAILED}
_NO_SPACE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


class StoreFullError(StoreError):
    """The disk (or a quota) ran out while writing; the episode being written was discarded."""


@dataclass(frozen=True)
class WriteResult:
    """What :meth:`EpisodeStore.write` did with one episode."""

    key: str
    committed: bool
    """False when the key was already in the store (the episode was not written again)."""
    success: bool
    steps: int
    raw_bytes: int
    """Bytes of the episode's arrays in memory."""
    stored_bytes: int
    """Bytes on disk after compression (0 when not committed)."""
    pack_seconds: float
    """Encoding (compressing) the episode, wherever it was packed."""
    commit_seconds: float
    """Writing its files into the store and renaming them into place."""


class EpisodeStore:
    """An open store. Create or open with :meth:`open_for_writing`, read with :meth:`open`.

    Listing methods look at the disk on every call; an episode once listed never changes, so
    the arrays of listed episodes are cached.
    """

    def __init__(self, path: Path, shapes: StoreShapes, created_with: dict[str, Any]) -> None:
        self.path = path
        self.shapes = shapes
        self.created_with = created_with
        """``preset`` and ``created`` (UNIX seconds) recorded when the store was made."""
        self._store = LocalStore(path, read_only=True)
        self._arrays: dict[tuple[str, str], zarr.Array] = {}
        self._groups: dict[str, zarr.Group] = {}
        self._frames: dict[tuple[str, str], FrameShards | None] = {}

    # -- opening --------------------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> "EpisodeStore":
        """Open an existing store to read; refuses a missing store or another schema version."""
        path = Path(path)
        if not (path / "zarr.json").is_file():
            raise StoreError(f"no episode store at {path}")
        return cls._from_root(path)

    @classmethod
    def open_for_writing(cls, path: str | os.PathLike[str], shapes: StoreShapes, preset: str) -> "EpisodeStore":
        """Open the store at ``path``, creating it (and its parents) if missing.

        Refuses, changing nothing, a store of another schema version or other ``shapes``, and a
        path that exists but is not a store. Safe when many processes create the same store at once.
        """
        path = Path(path)
        if not (path / "zarr.json").is_file():
            _create(path, shapes, preset)
        store = cls._from_root(path)
        store._check_shapes(shapes, preset)
        store._remove_abandoned_staging()
        return store

    @classmethod
    def check_writable(cls, path: str | os.PathLike[str], shapes: StoreShapes, preset: str) -> None:
        """Raise what :meth:`open_for_writing` would raise, without creating or changing anything."""
        path = Path(path)
        if (path / "zarr.json").is_file():
            cls._from_root(path)._check_shapes(shapes, preset)
            return
        _check_creatable(path)

    @classmethod
    def _from_root(cls, path: Path) -> "EpisodeStore":
        try:
            root = zarr.open_group(LocalStore(path, read_only=True), mode="r", zarr_format=3, use_consolidated=False)
        except Exception as error:  # zarr raises several types for a foreign or damaged root
            raise StoreError(f"{path} is not a doorpass episode store ({error})") from None
        info = root.attrs.get(ROOT_ATTR)
        if not isinstance(info, dict) or "schema_version" not in info:
            raise StoreError(f"{path} is a zarr group but not a doorpass episode store")
        if info["schema_version"] != SCHEMA_VERSION:
            raise StoreMismatchError(
                f"store {path} has schema version {info['schema_version']}; "
                f"this doorpass reads and writes version {SCHEMA_VERSION}"
            )
        return cls(path, StoreShapes.from_json(info["shapes"]), dict(info.get("created_with", {})))

    # -- listing and reading --------------------------------------------------------------------

    def keys(self, kind: Kind = "success") -> list[str]:
        """Keys of the committed episodes of ``kind``, in (collection seed, index) order; fresh each call."""
        folder = self.path / _GROUP_OF_KIND[kind]
        with os.scandir(folder) as entries:
            return sort_keys([entry.name for entry in entries if entry.is_dir() and not entry.name.startswith(".")])

    def kind_of(self, key: str) -> Kind | None:
        """``"success"``, ``"failed"``, or ``None`` if ``key`` is not committed."""
        for kind, group in _GROUP_OF_KIND.items():
            if (self.path / group / key).is_dir():
                return kind  # type: ignore[return-value]
        return None

    def fingerprint(self, keys: list[str] | None = None) -> str:
        """A short hash naming a set of episodes (default: every successful one).

        Committed episodes never change, so the keys and the schema version name the data.
        """
        keys = self.keys() if keys is None else sort_keys(list(keys))
        digest = hashlib.sha256(f"doorpass-store-v{SCHEMA_VERSION}\n".encode())
        for key in keys:
            digest.update(f"{key}\n".encode())
        return digest.hexdigest()[:16]

    def meta(self, key: str) -> EpisodeMeta:
        """The :class:`EpisodeMeta` of a committed episode."""
        return EpisodeMeta.from_json(self._group(key).attrs["meta"])

    def attrs(self, key: str) -> dict[str, Any]:
        """All attributes of an episode: ``meta``, ``stage_names``, ``steps``, ``collection``."""
        return self._group(key).attrs.asdict()

    def steps(self, key: str) -> int:
        """Number of control steps T of an episode."""
        return int(self._group(key).attrs["steps"])

    def array(self, key: str, name: str) -> zarr.Array:
        """The zarr array ``name`` (``"state"``, ``"images/head"``, ...) of an episode, shape (T, ...)."""
        cached = self._arrays.get((key, name))
        if cached is None:
            node = self._group(key)[name]
            if not isinstance(node, zarr.Array):
                raise KeyError(f"'{name}' of episode {key} is a group, not an array")
            cached = self._arrays[(key, name)] = node
        return cached

    def read(self, key: str, name: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Steps ``start:stop`` (slice semantics) of array ``name`` of an episode, shape (stop - start, ...).

        Camera frames are read straight from their shard files (:mod:`doorpass.data.frames`).
        """
        array = self.array(key, name)
        start, stop, _ = slice(start, stop).indices(array.shape[0])
        stop = max(start, stop)
        if name.startswith(f"{IMAGES}/"):
            if (key, name) not in self._frames:
                self._frames[(key, name)] = FrameShards.of(self.path / self._group_path(key) / name)
            frames = self._frames[(key, name)]
            if frames is not None:
                return frames.read(start, stop)
        return np.asarray(array[start:stop])

    def read_episode(self, key: str) -> Episode:
        """A whole committed episode."""
        return read_episode_group(self._group(key))

    def _group(self, key: str) -> zarr.Group:
        group = self._groups.get(key)
        if group is None:
            path = self._group_path(key)
            group = self._groups[key] = zarr.open_group(self._store, path=path, mode="r", use_consolidated=False)
        return group

    def _group_path(self, key: str) -> str:
        """``episodes/<key>`` or ``failed/<key>``; ``KeyError`` if the episode is not committed."""
        kind = self.kind_of(key)
        if kind is None:
            raise KeyError(f"no episode {key} in store {self.path}")
        return f"{_GROUP_OF_KIND[kind]}/{key}"

    def stored_bytes(self) -> int:
        """Bytes of the whole store on disk."""
        return directory_bytes(self.path)

    # -- writing --------------------------------------------------------------------------------

    def write(self, episode: Episode, collection: dict[str, Any] | None = None) -> WriteResult:
        """Pack ``episode`` (:func:`~doorpass.data.episode_io.pack_episode`) and :meth:`commit` it."""
        return self.commit(pack_episode(episode, collection or {}))

    def commit(self, packed: PackedEpisode) -> WriteResult:
        """Add a packed episode whole, or not at all, under its key (collection seed, index).

        An episode whose key is already committed is not written again (``committed=False``).
        Raises :class:`StoreMismatchError` for an episode of other shapes and
        :class:`StoreFullError` when the disk fills; either way the store is as it was.
        """
        started = time.perf_counter()
        offered = StoreShapes(image=packed.image_shape, cameras=packed.cameras)  # type: ignore[arg-type]
        self._check_shapes(offered, packed.preset)
        key = packed.key
        committed = False
        if self.kind_of(key) is None:
            staging = self.path / STAGING / _staging_name(key)
            target = self.path / (EPISODES if packed.success else FAILED) / key
            try:
                write_files(staging, packed.files)
                committed = _rename_if_absent(staging, target)
            except OSError as error:
                shutil.rmtree(staging, ignore_errors=True)
                if error.errno in _NO_SPACE:
                    message = f"no space left writing episode {key} to {self.path}: {error.strerror}"
                    raise StoreFullError(message) from None
                raise StoreError(f"cannot write episode {key} to {self.path}: {error}") from None
            except BaseException:
                shutil.rmtree(staging, ignore_errors=True)
                raise
            if not committed:
                shutil.rmtree(staging, ignore_errors=True)
        return WriteResult(
            key=key,
            committed=committed,
            success=packed.success,
            steps=packed.steps,
            raw_bytes=packed.raw_bytes,
            stored_bytes=packed.stored_bytes if committed else 0,
            pack_seconds=packed.pack_seconds,
            commit_seconds=time.perf_counter() - started,
        )

    def _check_shapes(self, shapes: StoreShapes, preset: str) -> None:
        difference = self.shapes.difference(shapes)
        if difference is not None:
            raise StoreMismatchError(
                f"store {self.path} holds {difference} (made with preset '{self.created_with.get('preset')}'): "
                f"use another store for preset '{preset}'"
            )

    def _remove_abandoned_staging(self) -> None:
        """Remove staged episodes of writers on this machine that died before committing."""
        host = socket.gethostname()
        with os.scandir(self.path / STAGING) as entries:
            for entry in entries:
                owner = _staging_owner(entry.name)
                if entry.is_dir() and owner is not None and owner[0] == host and not _process_alive(owner[1]):
                    shutil.rmtree(entry.path, ignore_errors=True)


def _check_creatable(path: Path) -> None:
    """Raise :class:`StoreError` unless a store can be made at ``path`` (missing or an empty folder)."""
    if path.exists() and not path.is_dir():
        raise StoreError(f"cannot create store at {path}: it exists and is not a directory")
    if path.is_dir() and any(path.iterdir()) and not (path / "zarr.json").is_file():
        raise StoreError(f"{path} exists, is not empty and is not a doorpass episode store")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise StoreError(f"cannot create store at {path}: {existing} is not a writable directory")


def _create(path: Path, shapes: StoreShapes, preset: str) -> None:
    """Create an empty store at ``path`` atomically: built beside it, then renamed into place."""
    if (path / "zarr.json").is_file():
        return  # another writer created it a moment ago
    _check_creatable(path)
    building = path.parent / f".{path.name}.creating.{uuid.uuid4().hex[:8]}"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        root = zarr.open_group(LocalStore(building), mode="w-", zarr_format=3)
        root.attrs[ROOT_ATTR] = {
            "schema_version": SCHEMA_VERSION,
            "shapes": shapes.to_json(),
            "created_with": {"preset": preset, "created": time.time()},
            "layout": "see docs/store.md of doorpass",
        }
        for name in GROUPS:
            root.create_group(name)
        if not _rename_if_absent(building, path):
            shutil.rmtree(building, ignore_errors=True)  # another process created it first
    except OSError as error:
        shutil.rmtree(building, ignore_errors=True)
        reason = error.strerror or str(error)
        raise StoreError(f"cannot create store at {path}: {reason}") from None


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


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return True
