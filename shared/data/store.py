"""The episode store: a zarr v3 hierarchy, in a directory or on object storage, that many writers
fill and trainers read while it grows.

Layout (``docs/store.md``): the root group's ``doorpass_store`` attribute holds the schema version
and per-step shapes; ``episodes/<key>`` are successful expert episodes (training data),
``failed/<key>`` failed ones, ``staging/`` episodes being written. Each episode (named by collection
seed and index) is committed whole or not at all and never twice: by an atomic rename in a
directory (:mod:`doorpass.data.local_files`), by a claim and a completion record written last on
object storage (:mod:`doorpass.data.object_files`). Episodes arrive packed
(:mod:`doorpass.data.episode_io`: compressed where they were made), so committing one is a few file
writes. Readers list the episodes on every call (no consolidated metadata), so episodes added later
appear.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import zarr
from zarr.core.buffer import Buffer
from zarr.storage import MemoryStore

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.data.episode_io import PackedEpisode, pack_episode, read_episode_group
from doorpass.data.files import StoreFiles, open_files
from doorpass.data.frames import FrameShards
from doorpass.data.local_files import StoreFullError
from doorpass.data.schema import (
    EPISODES,
    FAILED,
    GROUPS,
    IMAGES,
    ROOT_ATTR,
    SCHEMA_VERSION,
    StoreError,
    StoreMismatchError,
    StoreShapes,
    sort_keys,
)

Kind = Literal["success", "failed"]
_GROUP_OF_KIND: dict[str, str] = {"success": EPISODES, "failed": FAILED}

__all__ = ["EpisodeStore", "Kind", "StoreFullError", "WriteResult"]

READS_AT_ONCE = 16
"""Concurrent reads of :meth:`EpisodeStore.read_many`: a cpu-small batch (32 windows x 3 cameras)
from object storage waits for about 6 round trips instead of 96."""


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
    """Writing its files into the store and publishing them (rename, or completion record)."""


class EpisodeStore:
    """An open store. Create or open with :meth:`open_for_writing`, read with :meth:`open`.

    ``path`` is a directory or ``s3://bucket/prefix`` (:mod:`doorpass.data.location`). Listing
    methods look at the store on every call; an episode once listed never changes, so the arrays
    of listed episodes are cached.
    """

    def __init__(self, files: StoreFiles, shapes: StoreShapes, created_with: dict[str, Any]) -> None:
        self.files = files
        self.path = files.location
        """The store's directory or ``s3://`` URL, as it was given."""
        self.shapes = shapes
        self.created_with = created_with
        """``preset`` and ``created`` (UNIX seconds) recorded when the store was made."""
        self._store = files.zarr_store()
        self._arrays: dict[tuple[str, str], zarr.Array] = {}
        self._groups: dict[str, zarr.Group] = {}
        self._frames: dict[tuple[str, str], FrameShards | None] = {}

    def __reduce__(self) -> tuple[Any, tuple[str]]:
        # A DataLoader worker started by forkserver receives the store by name and opens it itself:
        # open connections and caches do not travel between processes.
        return (EpisodeStore.open, (self.path,))

    # -- opening --------------------------------------------------------------------------------

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> "EpisodeStore":
        """Open an existing store to read; refuses a missing store or another schema version."""
        files = open_files(path)
        root = files.read("zarr.json")
        if root is None:
            raise StoreError(f"no episode store at {files.location}")
        return cls._from_root(files, root)

    @classmethod
    def open_for_writing(cls, path: str | os.PathLike[str], shapes: StoreShapes, preset: str) -> "EpisodeStore":
        """Open the store at ``path``, creating it (and its parents) if missing.

        Refuses, changing nothing, a store of another schema version or other ``shapes``, and a
        path that exists but is not a store. Safe when many processes create the same store at once.
        """
        files = open_files(path)
        root = files.read("zarr.json")
        if root is None:
            files.create(_root_files(shapes, preset))
            root = files.read("zarr.json") or b""
        store = cls._from_root(files, root)
        store._check_shapes(shapes, preset)
        files.remove_abandoned()
        return store

    @classmethod
    def check_writable(cls, path: str | os.PathLike[str], shapes: StoreShapes, preset: str) -> "EpisodeStore | None":
        """Raise what :meth:`open_for_writing` would raise, without creating or changing anything;
        the store open for reading if there is one, ``None`` if it would be created."""
        files = open_files(path)
        root = files.read("zarr.json")
        if root is None:
            files.check_creatable()
            return None
        store = cls._from_root(files, root)
        store._check_shapes(shapes, preset)
        return store

    @classmethod
    def _from_root(cls, files: StoreFiles, root: bytes) -> "EpisodeStore":
        """The store whose root group metadata (its ``zarr.json``) is ``root``."""
        path = files.location
        try:
            meta = json.loads(root)
            if meta.get("zarr_format") != 3 or meta.get("node_type") != "group":
                raise ValueError("its root is not a zarr v3 group")
        except (ValueError, AttributeError) as error:  # not JSON, or JSON but not a dict
            raise StoreError(f"{path} is not a doorpass episode store ({error})") from None
        info = meta.get("attributes", {}).get(ROOT_ATTR)
        if not isinstance(info, dict) or "schema_version" not in info:
            raise StoreError(f"{path} is a zarr group but not a doorpass episode store")
        if info["schema_version"] != SCHEMA_VERSION:
            raise StoreMismatchError(
                f"store {path} has schema version {info['schema_version']}; "
                f"this doorpass reads and writes version {SCHEMA_VERSION}"
            )
        return cls(files, StoreShapes.from_json(info["shapes"]), dict(info.get("created_with", {})))

    # -- listing and reading --------------------------------------------------------------------

    def keys(self, kind: Kind = "success") -> list[str]:
        """Keys of the committed episodes of ``kind``, in (collection seed, index) order; fresh each call."""
        return sort_keys(self.files.committed(_GROUP_OF_KIND[kind]))

    def kind_of(self, key: str) -> Kind | None:
        """``"success"``, ``"failed"``, or ``None`` if ``key`` is not committed."""
        for kind, group in _GROUP_OF_KIND.items():
            if self.files.is_committed(group, key):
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
                self._frames[(key, name)] = FrameShards.of(self.files, f"{self._group_path(key)}/{name}")
            frames = self._frames[(key, name)]
            if frames is not None:
                return frames.read(start, stop)
        return np.asarray(array[start:stop])

    def read_many(self, reads: Sequence[tuple[str, str, int, int]]) -> list[np.ndarray]:
        """:meth:`read` of every ``(key, name, start, stop)``, up to :data:`READS_AT_ONCE` at a time:
        a read from object storage mostly waits for its round trip."""
        if len(reads) <= 1:
            return [self.read(*read) for read in reads]
        with ThreadPoolExecutor(min(READS_AT_ONCE, len(reads))) as pool:  # per call: safe across fork
            return list(pool.map(lambda read: self.read(*read), reads))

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
        """Bytes of the whole store (every file or object)."""
        return self.files.stored_bytes()

    # -- writing --------------------------------------------------------------------------------

    def write(self, episode: Episode, collection: dict[str, Any] | None = None) -> WriteResult:
        """Pack ``episode`` (:func:`~doorpass.data.episode_io.pack_episode`) and :meth:`commit` it."""
        return self.commit(pack_episode(episode, collection or {}))

    def commit(self, packed: PackedEpisode) -> WriteResult:
        """Add a packed episode whole, or not at all, under its key (collection seed, index).

        An episode whose key is already committed (or, on object storage, being committed by a live
        writer) is not written again (``committed=False``). Raises :class:`StoreMismatchError` for
        an episode of other shapes, :class:`StoreFullError` when the disk fills and
        :class:`StoreError` when the object store refuses; either way readers see the store as it was.
        """
        started = time.perf_counter()
        offered = StoreShapes(image=packed.image_shape, cameras=packed.cameras)  # type: ignore[arg-type]
        self._check_shapes(offered, packed.preset)
        key = packed.key
        committed = False
        if self.kind_of(key) is None:
            committed = self.files.commit(EPISODES if packed.success else FAILED, key, packed.files)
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


def _root_files(shapes: StoreShapes, preset: str) -> dict[str, bytes]:
    """The files of an empty store (root group with its attribute, and the empty groups), in memory."""
    buffers: dict[str, Buffer] = {}
    root = zarr.open_group(MemoryStore(buffers), mode="w-", zarr_format=3)
    root.attrs[ROOT_ATTR] = {
        "schema_version": SCHEMA_VERSION,
        "shapes": shapes.to_json(),
        "created_with": {"preset": preset, "created": time.time()},
        "layout": "see docs/store.md of doorpass",
    }
    for name in GROUPS:
        root.create_group(name)
    return {path: buffer.to_bytes() for path, buffer in buffers.items()}
