"""``doorpass dataset info`` and ``doorpass dataset export``: what a store holds, and a copy of its
training data in the diffusion_policy replay-buffer layout.

The export is a zarr group (format 2, so zarr 2.x tools such as diffusion_policy's ``ReplayBuffer``
open it as well as zarr 3): ``data/<name>`` arrays with every successful episode concatenated along
time, and ``meta/episode_ends`` (n_episodes,) int64, the exclusive end step of each episode.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import uuid
from pathlib import Path
from typing import Any

import numcodecs
import numpy as np
import zarr
from zarr.storage import LocalStore

from doorpass.progress import progress
from doorpass.data import SCHEMA_VERSION, EpisodeStore, StoreError, parse_key
from doorpass.data.episode_io import directory_bytes
from doorpass.data.location import store_location
from doorpass.data.schema import IMAGES, VECTOR_ARRAYS

EXPORT_ATTR = "doorpass_export"
"""Root attribute of an export: source store, fingerprint, episode keys and vector layouts."""

VECTOR_CHUNK_STEPS = 4096
"""Steps per chunk of the exported vector arrays."""


def info(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass dataset info``."""
    store = EpisodeStore.open(args.store)
    successes, failed = store.keys("success"), store.keys("failed")
    presets: collections.Counter[str] = collections.Counter()
    scenarios: collections.Counter[str] = collections.Counter()
    by_collection: collections.Counter[str] = collections.Counter()
    steps = {"success": 0, "failed": 0}
    for kind, keys in (("success", successes), ("failed", failed)):
        for key in keys:
            attrs = store.attrs(key)
            steps[kind] += int(attrs["steps"])
            presets[attrs["meta"]["preset"]] += 1
            scenarios[attrs["meta"]["scenario"]] += 1
            by_collection[str(parse_key(key)[0])] += 1
    total = len(successes) + len(failed)
    return {
        "episodes": total,
        "successes": len(successes),
        "failed": len(failed),
        "success_rate": len(successes) / total if total else 0.0,
        "steps": steps["success"],
        "failed_steps": steps["failed"],
        "bytes": store.stored_bytes(),
        "schema_version": SCHEMA_VERSION,
        "preset": store.created_with.get("preset"),
        "presets": dict(presets),
        "scenarios": dict(scenarios),
        "collections": dict(by_collection),
        "shapes": {name: list(shape) for name, shape in store.shapes.per_step().items()},
        "fingerprint": store.fingerprint(),
        "store": str(store.path),
    }


def export(args: argparse.Namespace) -> dict[str, Any]:
    """Handler of ``doorpass dataset export``: successful episodes into a replay buffer at ``--out``."""
    store = EpisodeStore.open(args.store)
    out = Path(args.out)
    if out.exists():
        raise StoreError(f"{out} already exists: give a new --out path")
    keys = store.keys("success")
    if not keys:
        raise StoreError(f"store {store.path} has no successful episodes to export")
    partial = out.parent / f".{out.name}.partial.{uuid.uuid4().hex[:8]}"
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        steps = _write_replay_buffer(store, keys, partial)
        os.rename(partial, out)
    except OSError as error:
        shutil.rmtree(partial, ignore_errors=True)
        raise StoreError(f"cannot write the export to {out}: {error.strerror or error}") from None
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return {
        "episodes": len(keys),
        "successes": len(keys),
        "steps": steps,
        "bytes": directory_bytes(out),
        "fingerprint": store.fingerprint(keys),
        "store": str(store.path),
        "out": str(out),
    }


def _write_replay_buffer(store: EpisodeStore, keys: list[str], path: Path) -> int:
    """Write ``keys`` of ``store`` into a new format-2 zarr group at ``path``; returns total steps."""
    lengths = np.array([store.steps(key) for key in keys], dtype=np.int64)
    total = int(lengths.sum())
    root = zarr.open_group(LocalStore(path), mode="w-", zarr_format=2)
    data = root.create_group("data")
    meta = root.create_group("meta")
    meta.create_array("episode_ends", data=np.cumsum(lengths), chunks=(len(keys),))
    shapes = store.shapes
    image_codec = numcodecs.Blosc(cname="zstd", clevel=3, shuffle=numcodecs.Blosc.BITSHUFFLE)
    targets: dict[str, zarr.Array] = {}
    for camera in shapes.cameras:
        targets[f"{IMAGES}/{camera}"] = data.create_array(
            camera, shape=(total, *shapes.image), dtype=np.uint8, chunks=(1, *shapes.image), compressors=image_codec
        )
    first = keys[0]
    for name in VECTOR_ARRAYS:
        sample = store.array(first, name)
        targets[name] = data.create_array(
            name,
            shape=(total, *sample.shape[1:]),
            dtype=sample.dtype,
            chunks=(min(total, VECTOR_CHUNK_STEPS), *sample.shape[1:]),
            compressors=numcodecs.Blosc(cname="zstd", clevel=5, shuffle=numcodecs.Blosc.SHUFFLE),
        )
    start = 0
    for key, length in progress(zip(keys, lengths), total=len(keys), desc="export"):
        for name, target in targets.items():
            target[start : start + int(length)] = store.read(key, name)
        start += int(length)
    root.attrs[EXPORT_ATTR] = {
        "source_store": store_location(store.path),
        "source_schema_version": SCHEMA_VERSION,
        "fingerprint": store.fingerprint(keys),
        "episode_keys": keys,
        "stage_names": store.attrs(first)["stage_names"],
        "state_names": list(shapes.state_names),
        "action_names": list(shapes.action_names),
        "privileged_names": list(shapes.privileged_names),
    }
    return total
