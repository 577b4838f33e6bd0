"""The episode store on disk: whole-or-nothing episodes, many writers, refusals, growing readers."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from doorpass.data import (
    SCHEMA_VERSION,
    EpisodeStore,
    StoreError,
    StoreMismatchError,
    StoreShapes,
    episode_key,
)
from doorpass.data.frames import FrameShards
from doorpass.data.synthetic import synthetic_episode

SHAPES = StoreShapes.for_images(180, 240)

# A writer process: writes episodes FIRST..LAST-1 of collection 0 into STORE. With NOISE, the head
# camera is incompressible, so committing an episode writes tens of MB and a kill can land mid-commit.
WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from doorpass.data import EpisodeStore, StoreShapes
    from doorpass.data.synthetic import synthetic_episode
    store_path, first, last, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    noise = len(sys.argv) > 5
    store = EpisodeStore.open_for_writing(store_path, StoreShapes.for_images(180, 240), "paper")
    committed = 0
    for index in range(first, last):
        episode = synthetic_episode(0, index, steps=steps)
        if noise:
            shape = episode.images["head"].shape
            episode.images["head"] = np.random.default_rng(index).integers(0, 256, shape, dtype=np.uint8)
        committed += store.write(episode).committed
    print(committed)
    """
)


def snapshot(path: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``path`` with its size and modification time: to show nothing changed."""
    out = {}
    for folder, _, files in os.walk(path):
        for name in files:
            full = os.path.join(folder, name)
            info = os.stat(full)
            out[os.path.relpath(full, path)] = (info.st_size, info.st_mtime_ns)
    return out


def staged(path: Path) -> list[Path]:
    """Episodes being written (or abandoned) under a store's staging group."""
    return [p for p in (path / "staging").iterdir() if p.is_dir()]


def test_round_trip_and_plain_zarr_reads_it(tmp_path):
    store = EpisodeStore.open_for_writing(tmp_path / "s.zarr", SHAPES, "paper")
    episode = synthetic_episode(3, 7, steps=30)
    result = store.write(episode, {"node_id": "abc"})
    assert result.committed and result.key == episode_key(3, 7) == "c3-e000007"
    assert result.raw_bytes > result.stored_bytes > 0

    back = store.read_episode(result.key)
    for camera in episode.images:
        np.testing.assert_array_equal(back.images[camera], episode.images[camera])
    for name in ("state", "action", "privileged", "timestamp", "stage"):
        np.testing.assert_array_equal(getattr(back, name), getattr(episode, name))
    assert back.meta == episode.meta and back.stage_names == episode.stage_names
    np.testing.assert_array_equal(store.read(result.key, "images/left_wrist", 4, 7), episode.images["left_wrist"][4:7])
    assert store.steps(result.key) == 30 and store.attrs(result.key)["collection"] == {"node_id": "abc"}

    # No doorpass code: zarr alone finds the version, the episode and its arrays.
    root = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")
    assert root.attrs["doorpass_store"]["schema_version"] == SCHEMA_VERSION
    group = root["episodes/c3-e000007"]
    assert group["images/head"].shape == (30, 180, 240, 3)
    np.testing.assert_array_equal(group["action"][:], episode.action)
    assert group.attrs["meta"]["index"] == 7


def test_failures_are_kept_apart_and_keys_are_never_stored_twice(tmp_path):
    store = EpisodeStore.open_for_writing(tmp_path / "s.zarr", SHAPES, "paper")
    assert store.write(synthetic_episode(0, 0)).committed
    assert store.write(synthetic_episode(0, 1, success=False)).committed
    assert not store.write(synthetic_episode(0, 0)).committed
    assert not store.write(synthetic_episode(0, 1, success=False)).committed
    assert store.keys() == ["c0-e000000"]
    assert store.keys("failed") == ["c0-e000001"]
    assert store.kind_of("c0-e000001") == "failed" and store.kind_of("c0-e000002") is None


def test_reader_sees_episodes_written_later_by_another_process(tmp_path):
    path = tmp_path / "s.zarr"
    EpisodeStore.open_for_writing(path, SHAPES, "paper").write(synthetic_episode(0, 0))
    reader = EpisodeStore.open(path)
    before = reader.fingerprint()
    assert reader.keys() == ["c0-e000000"]
    subprocess.run([sys.executable, "-c", WRITER, str(path), "1", "3", "8"], check=True, capture_output=True)
    assert reader.keys() == ["c0-e000000", "c0-e000001", "c0-e000002"]
    assert reader.read(reader.keys()[-1], "state").shape == (8, 20)
    assert reader.fingerprint() != before
    assert reader.fingerprint(["c0-e000000"]) == before


def test_writer_killed_mid_episode_leaves_nothing_visible_and_a_rerun_redoes_it(tmp_path):
    path = tmp_path / "s.zarr"
    EpisodeStore.open_for_writing(path, SHAPES, "paper")
    writer = subprocess.Popen(
        [sys.executable, "-c", WRITER, str(path), "0", "4", "200", "noise"], stdout=subprocess.PIPE
    )
    # Wait for the second episode's staging directory, then kill the writer while it fills it.
    deadline = time.monotonic() + 120
    while not any(p.name.startswith("c0-e000001.") for p in staged(path)):
        assert writer.poll() is None and time.monotonic() < deadline, "writer ended before the kill"
        time.sleep(0.002)
    os.kill(writer.pid, signal.SIGKILL)
    writer.wait()

    reader = EpisodeStore.open(path)
    assert staged(path), "the kill must land mid-episode"
    assert reader.keys() == ["c0-e000000"]  # the episode being written is not visible
    assert reader.read_episode("c0-e000000").images["head"].shape == (200, 180, 240, 3)

    rerun = subprocess.run(
        [sys.executable, "-c", WRITER, str(path), "0", "4", "200", "noise"], check=True, capture_output=True, text=True
    )
    assert int(rerun.stdout) == 3  # all but the finished one, each once
    assert reader.keys() == [episode_key(0, i) for i in range(4)]
    assert not staged(path)  # the dead writer's partial episode was cleaned up
    for key in reader.keys():
        assert reader.read(key, "images/right_wrist").shape == (200, 180, 240, 3)


def test_many_writer_processes_at_once_lose_nothing_and_duplicate_nothing(tmp_path):
    path = tmp_path / "new" / "s.zarr"  # created by the writers themselves, at once
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, str(path), "0", "8", "6"], stdout=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    committed = [int(w.communicate()[0]) for w in writers]
    assert all(w.returncode == 0 for w in writers)
    assert sum(committed) == 8
    store = EpisodeStore.open(path)
    assert store.keys() == [episode_key(0, i) for i in range(8)]
    for key in store.keys():
        assert store.read_episode(key).meta.index == int(key.split("-e")[1])
    assert not staged(path)
    assert not [p for p in path.parent.iterdir() if p.name != "s.zarr"]  # no creation leftovers


def test_other_schema_version_or_shapes_are_refused_and_the_store_is_unchanged(tmp_path):
    path = tmp_path / "s.zarr"
    EpisodeStore.open_for_writing(path, SHAPES, "paper").write(synthetic_episode(0, 0))
    before = snapshot(path)
    with pytest.raises(StoreMismatchError, match="180x240 images, not 96x128"):
        EpisodeStore.open_for_writing(path, StoreShapes.for_images(96, 128), "small")
    with pytest.raises(StoreMismatchError, match="180x240 images"):
        EpisodeStore.open(path).write(synthetic_episode(0, 1, image_size=(96, 128)))
    assert snapshot(path) == before

    root = zarr.open_group(str(path), mode="r+")
    info = dict(root.attrs["doorpass_store"])
    root.attrs["doorpass_store"] = {**info, "schema_version": SCHEMA_VERSION + 1}
    before = snapshot(path)
    for open_store in (lambda: EpisodeStore.open(path), lambda: EpisodeStore.open_for_writing(path, SHAPES, "paper")):
        with pytest.raises(StoreMismatchError, match=f"schema version {SCHEMA_VERSION + 1}"):
            open_store()
    assert snapshot(path) == before


def test_paths_that_are_not_stores_are_refused(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(StoreError, match="cannot create store"):
        EpisodeStore.open_for_writing(tmp_path / "file" / "s.zarr", SHAPES, "paper")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "a.txt").write_text("keep me")
    with pytest.raises(StoreError, match="not a doorpass episode store"):
        EpisodeStore.open_for_writing(tmp_path / "notes", SHAPES, "paper")
    assert (tmp_path / "notes" / "a.txt").read_text() == "keep me"
    with pytest.raises(StoreError, match="no episode store"):
        EpisodeStore.open(tmp_path / "missing")


FULL_DISK_WRITER = textwrap.dedent(
    """
    import resource, sys
    import numpy as np
    from doorpass.data import EpisodeStore, StoreFullError
    from doorpass.data.synthetic import synthetic_episode
    store = EpisodeStore.open(sys.argv[1])
    episode = synthetic_episode(0, 1, steps=64)
    noise = np.random.default_rng(0).integers(0, 256, episode.images["head"].shape, dtype=np.uint8)
    episode.images["head"] = noise  # incompressible: its shard file outgrows the limit
    resource.setrlimit(resource.RLIMIT_FSIZE, (1 << 20, resource.RLIM_INFINITY))
    try:
        store.write(episode)
    except StoreFullError as error:
        print(error)
        sys.exit(3)
    """
)


def test_full_disk_discards_the_episode_and_keeps_the_store(tmp_path):
    path = tmp_path / "s.zarr"
    EpisodeStore.open_for_writing(path, SHAPES, "paper").write(synthetic_episode(0, 0))
    before = snapshot(path)
    # A file-size limit fails writes the way a full disk does (EFBIG, like ENOSPC).
    run = subprocess.run([sys.executable, "-c", FULL_DISK_WRITER, str(path)], capture_output=True, text=True)
    assert run.returncode == 3, run.stderr
    assert "no space left writing episode c0-e000001" in run.stdout
    assert snapshot(path) == before
    assert EpisodeStore.open(path).keys() == ["c0-e000000"]


@pytest.mark.parametrize("steps", [1, 2, 7, 64, 67, 130])
def test_frames_read_from_shard_files_equal_what_zarr_reads(tmp_path, steps):
    store = EpisodeStore.open_for_writing(tmp_path / "s.zarr", SHAPES, "paper")
    episode = synthetic_episode(0, 0, steps=steps)
    noise = np.random.default_rng(steps).integers(0, 256, episode.images["head"].shape, dtype=np.uint8)
    episode.images["head"] = noise  # every frame different
    key = store.write(episode).key
    reader = EpisodeStore.open(tmp_path / "s.zarr")
    # The layout pack_episode writes is the one the direct reader takes (else reads go through zarr).
    assert FrameShards.of(reader.files, f"episodes/{key}/images/head") is not None
    zarr_array = zarr.open_group(str(tmp_path / "s.zarr"), mode="r")[f"episodes/{key}/images/head"]
    rng = np.random.default_rng(0)
    ranges = [(0, steps), (0, 1), (steps - 1, steps), (steps, steps)] + [
        tuple(sorted(rng.integers(0, steps + 1, 2))) for _ in range(20)
    ]
    for start, stop in ranges:
        np.testing.assert_array_equal(reader.read(key, "images/head", start, stop), zarr_array[start:stop])
    np.testing.assert_array_equal(reader.read(key, "images/head"), noise)
    np.testing.assert_array_equal(reader.read(key, "images/head", -3), noise[-3:])


def test_abandoned_staging_is_removed_even_when_the_host_name_has_dots(tmp_path, monkeypatch):
    monkeypatch.setattr("doorpass.data.local_files.socket.gethostname", lambda: "node7.cluster.local")
    path = tmp_path / "s.zarr"
    EpisodeStore.open_for_writing(path, SHAPES, "paper")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    abandoned = path / "staging" / f"c0-e000001.node7.cluster.local.{dead.pid}.0123abcd"
    in_progress = path / "staging" / f"c0-e000002.node7.cluster.local.{os.getpid()}.4567cdef"
    other_host = path / "staging" / f"c0-e000003.node8.cluster.local.{dead.pid}.89abcdef"
    for folder in (abandoned, in_progress, other_host):
        (folder / "images").mkdir(parents=True)
    EpisodeStore.open_for_writing(path, SHAPES, "paper")
    assert sorted(staged(path)) == sorted([in_progress, other_host])
