"""One :class:`~doorpass.data.episode.Episode` as one zarr v3 group, and back.

An episode is first *packed*: zarr encodes its group into memory, giving the group's files
(relative path -> bytes, compressed). Packing is the expensive part (compressing the frames) and
runs wherever the episode was made; committing the files into a store is then a few file writes
(:meth:`doorpass.data.store.EpisodeStore.commit`), so one writer keeps up with many rollout
workers, and an episode crosses the network compressed.

Group layout (see ``docs/store.md``)::

    images/<camera>   (T, H, W, 3) uint8   chunks of FRAMES_PER_CHUNK frames, shards of up to FRAMES_PER_SHARD
    state             (T, 20) float32
    action            (T, 17) float32
    privileged        (T, 10) float32
    timestamp         (T,) float64         seconds since the episode started
    stage             (T,) int16           index into attrs["stage_names"]
    attrs: meta (EpisodeMeta as JSON), stage_names, steps, collection (where and how it was made)
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec, ZstdCodec
from zarr.core.buffer import Buffer
from zarr.storage import MemoryStore

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.data.schema import IMAGES, VECTOR_ARRAYS, episode_key

FRAMES_PER_CHUNK = 2
"""Frames per image chunk: a 3-frame training window decodes 2 chunks; one frame per chunk costs
about 60 % more to write (per-chunk overhead) for no faster reads."""
FRAMES_PER_SHARD = 64
"""Frames of one camera per file: few files per episode (network filesystems, object storage)."""
IMAGE_CODEC = ZstdCodec(level=-1)
"""zstd's fast mode: rendered frames (flat shading) compress about 10x at a fraction of a
millisecond per frame; bit-shuffled blosc was 2x slower and compressed worse on renders."""
IMAGE_ARRAY_CONFIG = {"write_empty_chunks": True}
"""Skip zarr's scan of every chunk for the fill value (a rendered frame is never all zero)."""


@dataclass(frozen=True)
class PackedEpisode:
    """An episode encoded as the files of its zarr group, ready to commit to any store."""

    key: str
    success: bool
    steps: int
    image_shape: tuple[int, ...]
    """(H, W, 3) of every camera."""
    cameras: tuple[str, ...]
    preset: str
    raw_bytes: int
    """Bytes of the episode's arrays in memory."""
    files: dict[str, bytes]
    """Path relative to the episode group -> contents (``zarr.json``, ``images/head/c/0/0/0/0``, ...)."""
    pack_seconds: float
    """Seconds spent validating and encoding the episode."""

    @property
    def stored_bytes(self) -> int:
        """Bytes of the encoded files (what the episode takes on disk)."""
        return sum(len(data) for data in self.files.values())


def pack_episode(episode: Episode, collection: dict[str, Any]) -> PackedEpisode:
    """Validate ``episode`` and encode it as a zarr group in memory.

    ``collection`` (JSON-ready) says where the episode was made (node, worker, seconds).
    """
    started = time.perf_counter()
    episode.validate()
    steps = episode.steps
    buffers: dict[str, Buffer] = {}
    group = zarr.open_group(MemoryStore(buffers), mode="w-", zarr_format=3)
    images = group.create_group(IMAGES)
    raw = 0
    for camera, frames in episode.images.items():
        frame_shape = frames.shape[1:]
        array = images.create_array(
            camera,
            shape=frames.shape,
            dtype=np.uint8,
            chunks=(min(steps, FRAMES_PER_CHUNK), *frame_shape),
            shards=(_shard_steps(steps), *frame_shape),
            compressors=IMAGE_CODEC,
            config=IMAGE_ARRAY_CONFIG,
            dimension_names=("step", "row", "column", "channel"),
        )
        array[...] = np.ascontiguousarray(frames)
        raw += frames.nbytes
    for name in VECTOR_ARRAYS:
        values = np.ascontiguousarray(getattr(episode, name))
        array = group.create_array(
            name,
            shape=values.shape,
            dtype=values.dtype,
            chunks=values.shape,
            compressors=BloscCodec(cname="zstd", clevel=5, shuffle="shuffle", typesize=values.dtype.itemsize),
            dimension_names=("step", "entry")[: values.ndim],
        )
        array[...] = values
        raw += values.nbytes
    group.attrs.update(
        {
            "meta": episode.meta.to_json(),
            "stage_names": list(episode.stage_names),
            "steps": steps,
            "collection": collection,
        }
    )
    meta = episode.meta
    first = next(iter(episode.images.values()))
    return PackedEpisode(
        key=episode_key(meta.collection_seed, meta.index),
        success=meta.success,
        steps=steps,
        image_shape=tuple(first.shape[1:]),
        cameras=tuple(episode.images),
        preset=meta.preset,
        raw_bytes=raw,
        files={path: buffer.to_bytes() for path, buffer in buffers.items()},
        pack_seconds=time.perf_counter() - started,
    )


def write_files(directory: Path, files: dict[str, bytes]) -> None:
    """Write a packed group's files under ``directory`` (created)."""
    for relative, data in files.items():
        path = directory / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)


def read_episode_group(group: zarr.Group) -> Episode:
    """The whole :class:`Episode` stored in ``group``."""
    attrs = group.attrs.asdict()
    images = group[IMAGES]
    return Episode(
        images={name: np.asarray(array[...]) for name, array in sorted(images.arrays())},
        meta=EpisodeMeta.from_json(attrs["meta"]),
        stage_names=tuple(attrs["stage_names"]),
        **{name: np.asarray(group[name][...]) for name in VECTOR_ARRAYS},
    )


def directory_bytes(directory: Path) -> int:
    """Bytes of all files under ``directory``."""
    total = 0
    for folder, _, files in os.walk(directory):
        for name in files:
            total += os.path.getsize(os.path.join(folder, name))
    return total


def _shard_steps(steps: int) -> int:
    """Frames per shard: a multiple of the chunk, at most FRAMES_PER_SHARD, no more than needed."""
    chunk = min(steps, FRAMES_PER_CHUNK)
    return min(FRAMES_PER_SHARD, -(-steps // chunk) * chunk)
