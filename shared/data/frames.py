"""Camera frames read straight from an image array's shard files, for training windows.

zarr's general read path costs several milliseconds per call in Python (about 8x the decoding
itself, ``bench/bench_store.py``); a training window reads 3 frames of 3 cameras. The image arrays
a store holds are written by :func:`doorpass.data.episode_io.pack_episode` in one fixed zarr v3
layout (``docs/store.md``): a regular grid of shards along time only, ``sharding_indexed`` with
inner codecs ``bytes`` + ``zstd`` and a ``bytes`` (little endian) + ``crc32c`` index at the end of
each shard file. For an array whose ``zarr.json`` says exactly that, :class:`FrameShards` reads a
window with one index lookup (cached: a committed episode never changes) and one byte-range read per
chunk (``pread`` in a directory, a ranged GET on object storage). Any other array is read through zarr.
"""

from __future__ import annotations

import json

import google_crc32c
import numcodecs
import numpy as np

from doorpass.data.files import StoreFiles

_EMPTY = 2**64 - 1
"""Offset and length of a chunk absent from its shard (it then holds the fill value)."""
_ZSTD = numcodecs.Zstd()
_INDEX_CODECS = [{"name": "bytes", "configuration": {"endian": "little"}}, {"name": "crc32c"}]


class FrameShards:
    """Frames ``(T, H, W, 3)`` uint8 of one image array, read from its shard files.

    ``directory`` is the array's path in ``files`` (``episodes/<key>/images/head``); ``shape`` the
    array's (T, H, W, 3); ``shard_steps`` and ``chunk_steps`` the frames per shard file and per chunk;
    ``fill`` the value of frames of a chunk absent from its shard.
    """

    def __init__(
        self, files: StoreFiles, directory: str, shape: tuple[int, ...], shard_steps: int, chunk_steps: int, fill: int
    ):
        self.files = files
        self.directory = directory
        self.shape = shape
        self.shard_steps = shard_steps
        self.chunk_steps = chunk_steps
        self.fill = fill
        self._indexes: dict[int, np.ndarray] = {}

    @classmethod
    def of(cls, files: StoreFiles, directory: str) -> "FrameShards | None":
        """A reader for the image array at ``directory`` of ``files``, or ``None`` if it has another layout."""
        meta = json.loads(files.read(f"{directory}/zarr.json") or b"{}")
        try:
            shape = tuple(meta["shape"])
            shard = meta["chunk_grid"]["configuration"]["chunk_shape"]
            (sharding,) = meta["codecs"]
            inner = sharding["configuration"]
            layout_is_ours = (
                meta["data_type"] == "uint8"
                and len(shape) == 4
                and meta["chunk_grid"]["name"] == "regular"
                and meta["chunk_key_encoding"] == {"name": "default", "configuration": {"separator": "/"}}
                and sharding["name"] == "sharding_indexed"
                and list(shard[1:]) == list(shape[1:])
                and list(inner["chunk_shape"][1:]) == list(shape[1:])
                and [c["name"] for c in inner["codecs"]] == ["bytes", "zstd"]
                and inner["index_codecs"] == _INDEX_CODECS
                and inner["index_location"] == "end"
                and shard[0] % inner["chunk_shape"][0] == 0
            )
        except (KeyError, TypeError, ValueError):
            return None
        if not layout_is_ours:
            return None
        return cls(files, directory, shape, int(shard[0]), int(inner["chunk_shape"][0]), int(meta["fill_value"]))

    def read(self, start: int, stop: int) -> np.ndarray:
        """Frames ``start:stop`` (0 <= start <= stop <= T), shape (stop - start, H, W, 3)."""
        frame = self.shape[1:]
        out = np.empty((stop - start, *frame), dtype=np.uint8)
        chunk = self.chunk_steps
        for first in range(start - start % chunk, stop, chunk):
            frames = self._chunk(first)
            lo, hi = max(start, first), min(stop, first + chunk)
            out[lo - start : hi - start] = frames[lo - first : hi - first]
        return out

    def _chunk(self, first: int) -> np.ndarray:
        """The (chunk_steps, H, W, 3) frames of the chunk starting at step ``first``."""
        shard, within = divmod(first, self.shard_steps)
        offset, length = self._index(shard)[within // self.chunk_steps]
        frame = self.shape[1:]
        if offset == _EMPTY:
            return np.full((self.chunk_steps, *frame), self.fill, dtype=np.uint8)
        data = self.files.read_range(self._shard_path(shard), int(offset), int(length))
        return np.frombuffer(_ZSTD.decode(data), dtype=np.uint8).reshape(self.chunk_steps, *frame)

    def _index(self, shard: int) -> np.ndarray:
        """(chunks per shard, 2) uint64 offsets and lengths of shard ``shard``, checksum verified."""
        index = self._indexes.get(shard)
        if index is None:
            count = self.shard_steps // self.chunk_steps
            size = 16 * count + 4
            raw = self.files.read_tail(self._shard_path(shard), size)
            if np.uint32(google_crc32c.value(raw[:-4])).tobytes() != raw[-4:]:
                raise ValueError(f"shard index of {self._shard_path(shard)} fails its checksum")
            index = self._indexes[shard] = np.frombuffer(raw[:-4], dtype="<u8").reshape(count, 2)
        return index

    def _shard_path(self, shard: int) -> str:
        return f"{self.directory}/c/{shard}/0/0/0"
