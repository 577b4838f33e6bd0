"""The episode store on object storage (``s3://bucket/prefix``), against a real S3 server.

The server is moto's (``moto[server]`` from PyPI), started here as its own process on a loopback
port with authentication on: requests are signed and checked against an access key made through
its IAM API, so wrong credentials are refused as a real store refuses them. The store talks to it
through the same client (obstore, in zarr's ``ObjectStore``) and environment variables a user sets.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import uuid

import boto3
import numpy as np
import obstore
import pytest
import ray.cloudpickle
import zarr
from obstore.store import S3Store
from zarr.storage import ObjectStore

from doorpass.data import EpisodeStore, StoreError, StoreShapes, episode_key
from doorpass.data.synthetic import synthetic_episode, synthetic_rollout
from doorpass.services.collector.collect import CollectionRequest, collect
from doorpass.services.trainer.config import load_train_config, resolve_policy_config
from doorpass.services.trainer.data import batches, select_episodes, training_windows
from doorpass.sim.config import SimConfig

ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])

BUCKET = "doorpass-test"
SIM = SimConfig()
SHAPES = StoreShapes.for_images(SIM.images.height, SIM.images.width)
DOORPASS = [sys.executable, "-m", "doorpass.cli"]

# A writer process, as in test_store.py: episodes FIRST..LAST-1 of collection 0 into the store at
# URL; with NOISE the head camera is incompressible, so a commit uploads tens of MB.
WRITER = textwrap.dedent(
    """
    import sys
    import numpy as np
    from doorpass.data import EpisodeStore, StoreShapes
    from doorpass.data.synthetic import synthetic_episode
    url, first, last, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
    store = EpisodeStore.open_for_writing(url, StoreShapes.for_images(180, 240), "paper")
    committed = 0
    for index in range(first, last):
        episode = synthetic_episode(0, index, steps=steps)
        if len(sys.argv) > 5:
            shape = episode.images["head"].shape
            episode.images["head"] = np.random.default_rng(index).integers(0, 256, shape, dtype=np.uint8)
        committed += store.write(episode).committed
    print(committed)
    """
)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def s3_server(tmp_path_factory):
    """moto's S3 server with authentication on, an access key allowed everything, and a bucket."""
    port = free_port()
    log = open(tmp_path_factory.mktemp("moto") / "server.log", "wb")
    # The first 3 requests are let through unsigned: they create the user, its key and its policy.
    env = {**os.environ, "INITIAL_NO_AUTH_ACTION_COUNT": "3"}
    # moto of this environment, not whatever `moto_server` comes first on PATH
    command = [sys.executable, "-m", "moto.server", "-H", "127.0.0.1", "-p", str(port)]
    server = subprocess.Popen(command, stdout=log, stderr=log, env=env)
    endpoint = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 30
    while True:  # wait for the port without sending a request (it would count as one of the 3)
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert server.poll() is None and time.monotonic() < deadline, "moto_server did not start"
            time.sleep(0.1)
    iam = boto3.client("iam", endpoint_url=endpoint, region_name="us-east-1", aws_access_key_id="x", aws_secret_access_key="x")
    iam.create_user(UserName="collector")
    key = iam.create_access_key(UserName="collector")["AccessKey"]
    everything = {"Version": "2012-10-17", "Statement": [{"Effect": "Allow", "Action": "*", "Resource": "*"}]}
    iam.put_user_policy(UserName="collector", PolicyName="all", PolicyDocument=json.dumps(everything))
    credentials = {
        "AWS_ACCESS_KEY_ID": key["AccessKeyId"],
        "AWS_SECRET_ACCESS_KEY": key["SecretAccessKey"],
        "AWS_ENDPOINT_URL": endpoint,
        "AWS_REGION": "us-east-1",
    }
    boto3.client(
        "s3",
        endpoint_url=endpoint,
        region_name="us-east-1",
        aws_access_key_id=credentials["AWS_ACCESS_KEY_ID"],
        aws_secret_access_key=credentials["AWS_SECRET_ACCESS_KEY"],
    ).create_bucket(Bucket=BUCKET)
    yield credentials
    server.terminate()
    server.wait(timeout=10)
    log.close()


@pytest.fixture
def store_url(s3_server, monkeypatch):
    """A fresh prefix of the bucket, with the credentials in this process's environment (and so in
    its subprocesses')."""
    for name in ("AWS_ENDPOINT_URL_S3", "AWS_PROFILE", "AWS_SESSION_TOKEN", "AWS_DEFAULT_REGION"):
        monkeypatch.delenv(name, raising=False)
    for name, value in s3_server.items():
        monkeypatch.setenv(name, value)
    return f"s3://{BUCKET}/{uuid.uuid4().hex[:8]}/demos.zarr"


def objects(url: str) -> list[str]:
    """Every object under the store's prefix, listed with our own client (not through doorpass)."""
    bucket, _, prefix = url.removeprefix("s3://").partition("/")
    client = S3Store(bucket, prefix=prefix, client_options={"allow_http": True})
    return sorted(meta["path"] for batch in obstore.list(client) for meta in batch)


def plain_zarr(url: str) -> zarr.Group:
    """The store opened with zarr alone."""
    bucket, _, prefix = url.removeprefix("s3://").partition("/")
    client = S3Store(bucket, prefix=prefix, client_options={"allow_http": True})
    return zarr.open_group(ObjectStore(client, read_only=True), mode="r")


def request(url: str, episodes: int) -> CollectionRequest:
    return CollectionRequest(
        store=url, episodes=episodes, workers=2, seed=0, preset="paper", scenario="nominal", sim_config=SIM, shapes=SHAPES
    )


def test_collect_into_object_storage_read_back_and_resume(ray_session, store_url):
    first = collect(request(store_url, 4), synthetic_rollout)
    assert (first["written"], first["successes"], first["failed"]) == (4, 3, 1)  # index 3 fails
    again = collect(request(store_url, 6), synthetic_rollout)  # a larger collection completes it
    assert (again["written"], again["already_present"]) == (2, 4)

    store = EpisodeStore.open(store_url)
    assert store.keys() == [episode_key(0, i) for i in (0, 1, 2, 4, 5)]
    assert store.keys("failed") == [episode_key(0, 3)]
    expected = synthetic_rollout(SIM, "paper", "nominal", 0, 5)
    back = store.read_episode(episode_key(0, 5))
    for camera in expected.images:
        np.testing.assert_array_equal(back.images[camera], expected.images[camera])
    np.testing.assert_array_equal(back.action, expected.action)
    # frames through ranged GETs of the shard files, as the trainer reads them
    np.testing.assert_array_equal(store.read(episode_key(0, 5), "images/left_wrist", 5, 8), expected.images["left_wrist"][5:8])
    assert store.stored_bytes() > first["bytes"] + again["bytes"]  # the episodes and the groups' metadata

    root = plain_zarr(store_url)  # no doorpass code
    assert sorted(root["episodes"].group_keys()) == store.keys()
    assert root["episodes/c0-e000005/images/head"].shape == (24, 180, 240, 3)

    info = subprocess.run([*DOORPASS, "dataset", "info", "--store", store_url, "--json"], capture_output=True, text=True)
    assert info.returncode == 0, info.stderr
    summary = json.loads(info.stdout)
    assert (summary["episodes"], summary["successes"], summary["store"]) == (6, 5, store_url)
    assert summary["fingerprint"] == store.fingerprint()
    assert not [o for o in objects(store_url) if o.startswith("staging/") and o != "staging/zarr.json"]


def test_writer_killed_mid_commit_leaves_nothing_visible_and_a_rerun_completes(store_url):
    EpisodeStore.open_for_writing(store_url, SHAPES, "paper")
    args = [sys.executable, "-c", WRITER, store_url, "0", "3", "130", "noise"]
    writer = subprocess.Popen(args, stdout=subprocess.PIPE)
    bucket, _, prefix = store_url.removeprefix("s3://").partition("/")
    client = S3Store(bucket, prefix=prefix, client_options={"allow_http": True})
    deadline = time.monotonic() + 60
    while True:  # the second episode's claim appears when its commit starts: kill the writer then
        try:
            obstore.head(client, "staging/c0-e000001")
            break
        except FileNotFoundError:
            assert writer.poll() is None and time.monotonic() < deadline, "writer ended before the kill"
            time.sleep(0.005)
    os.kill(writer.pid, signal.SIGKILL)
    writer.wait()

    left = objects(store_url)
    assert "staging/c0-e000001" in left, "the kill must land mid-commit"
    assert "episodes/c0-e000001/zarr.json" not in left  # no completion record
    store = EpisodeStore.open(store_url)
    assert store.keys() == ["c0-e000000"] and store.kind_of("c0-e000001") is None
    assert sorted(plain_zarr(store_url)["episodes"].group_keys()) == ["c0-e000000"]

    rerun = subprocess.run(args, check=True, capture_output=True, text=True)
    assert int(rerun.stdout) == 2  # the killed one and the last, each once
    assert store.keys() == [episode_key(0, i) for i in range(3)]
    noise = np.random.default_rng(1).integers(0, 256, (130, 180, 240, 3), dtype=np.uint8)
    np.testing.assert_array_equal(store.read(episode_key(0, 1), "images/head"), noise)
    left = objects(store_url)
    assert [o for o in left if o.startswith("staging/")] == ["staging/zarr.json"]  # the dead claim is gone
    # every object belongs to the root or to a committed episode: the partial upload was replaced
    assert {o.split("/")[1] for o in left if o.startswith("episodes/") and o != "episodes/zarr.json"} == set(store.keys())


def test_two_writers_at_once_lose_nothing_and_duplicate_nothing(store_url):
    # both create the store and then race for every one of the same 6 episodes
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, store_url, "0", "6", "6"], stdout=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    committed = [int(w.communicate()[0]) for w in writers]
    assert all(w.returncode == 0 for w in writers)
    assert sum(committed) == 6
    store = EpisodeStore.open(store_url)
    assert store.keys() == [episode_key(0, i) for i in range(6)]
    for key in store.keys():
        episode = store.read_episode(key)
        np.testing.assert_array_equal(episode.state, synthetic_episode(0, episode.meta.index, steps=6).state)
    assert [o for o in objects(store_url) if o.startswith("staging/")] == ["staging/zarr.json"]


def test_the_trainer_loader_reads_object_storage_as_it_reads_a_directory(store_url, tmp_path):
    # 48x64 frames and a tiny policy: the loader, not the model, is under test
    config = load_train_config("cpu-small", ["policy_overrides.image_shape=[48, 64]"])
    policy = resolve_policy_config(config)
    for where in (store_url, str(tmp_path / "local.zarr")):
        store = EpisodeStore.open_for_writing(where, StoreShapes.for_images(48, 64), "test")
        for index in range(2):
            store.write(synthetic_episode(0, index, steps=16, image_size=(48, 64)))
    loaded = {}
    # one DataLoader worker: the object storage client does not survive fork, so it is started apart
    for where, workers in ((store_url, 1), (str(tmp_path / "local.zarr"), 0)):
        episodes = select_episodes(where, config)
        windows = training_windows(where, episodes.keys, policy)
        loaded[where] = next(batches(windows, batch_size=8, num_workers=workers, prefetch_factor=2, seed=3))
    assert select_episodes(store_url, config).store == store_url
    from_s3, from_disk = loaded.values()
    for camera in policy.cameras:
        assert from_s3["images"][camera].shape == (8, policy.n_obs_steps, 3, 48, 64)
        np.testing.assert_array_equal(from_s3["images"][camera].numpy(), from_disk["images"][camera].numpy())
    np.testing.assert_array_equal(from_s3["action"].numpy(), from_disk["action"].numpy())


def test_a_prefix_holding_other_objects_is_refused_and_kept(store_url):
    bucket, _, prefix = store_url.removeprefix("s3://").partition("/")
    obstore.put(S3Store(bucket, prefix=prefix, client_options={"allow_http": True}), "notes.txt", b"keep me")
    with pytest.raises(StoreError, match="holds objects and is not a doorpass episode store"):
        EpisodeStore.open_for_writing(store_url, SHAPES, "paper")
    assert objects(store_url) == ["notes.txt"]


@pytest.mark.parametrize(
    "command, setting, expected",
    [
        ("collect", {"AWS_SECRET_ACCESS_KEY": "not-the-secret"}, "the secret key (AWS_SECRET_ACCESS_KEY) does not match"),
        ("info", {"AWS_ACCESS_KEY_ID": "AKIANOSUCHKEY"}, "the access key (AWS_ACCESS_KEY_ID) is not known"),
        ("collect", {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{free_port()}"}, "cannot reach the object store at http://127.0.0.1:"),
        ("info", {"bucket": "no-such-bucket"}, "bucket 'no-such-bucket' does not exist"),
    ],
    ids=["wrong-secret", "unknown-key", "unreachable-endpoint", "missing-bucket"],
)
def test_bad_object_storage_settings_get_one_line_and_write_nothing(store_url, command, setting, expected):
    url = store_url
    if "bucket" in setting:
        url = store_url.replace(BUCKET, setting.pop("bucket"))
    args = {"collect": ["collect", "--store", url, "--episodes", "1"], "info": ["dataset", "info", "--store", url]}
    refused = subprocess.run(
        [*DOORPASS, *args[command]], capture_output=True, text=True, env={**os.environ, **setting}, timeout=120
    )
    assert refused.returncode == 2, refused.stderr
    assert refused.stderr.count("\n") == 1 and expected in refused.stderr, refused.stderr
    assert objects(store_url) == []  # nothing written
