"""A store's files on S3-compatible object storage (``s3://bucket/prefix``).

Object stores have no rename, so an episode is published differently than in a directory:

1. **Claim.** The writer creates ``staging/<key>`` (a small JSON: host, pid, time) with a
   conditional write that fails if the object exists (``If-None-Match: *``): one writer per key.
   A claim whose writer is gone (a dead process on this host, or older than
   :data:`CLAIM_LEASE_SECONDS`) is taken over with a write conditional on its ETag (``If-Match``),
   so two writers cannot both take it over.
2. **Chunks.** Holding the claim, the writer removes what a dead writer of the same key left, then
   writes every file of the episode group except its ``zarr.json``.
3. **Completion record.** The group's own ``zarr.json`` (its metadata and attributes) is written
   last. In zarr v3 a group without ``zarr.json`` does not exist, so neither doorpass readers
   (which list only keys whose ``zarr.json`` is there) nor plain zarr see an episode before it
   is whole. The claim is then deleted.

A writer killed anywhere leaves at most a claim and chunks nobody lists; the next writer of that
key (a resumed collection) or the next writer to open the store on that host clears them.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import obstore
from obstore.exceptions import AlreadyExistsError, BaseError, PreconditionError
from zarr.storage import ObjectStore

from doorpass.data.local_files import process_alive
from doorpass.data.location import S3Location
from doorpass.data.s3 import MISSING, bucket_missing, connect, translated
from doorpass.data.schema import EPISODES, FAILED, GROUPS, STAGING, StoreError

CLAIM_LEASE_SECONDS = 600.0
"""Age after which a claim counts as abandoned whoever made it. A commit holds its claim for the
seconds its uploads take, never for the rollout; the margin covers clock differences between hosts."""
UPLOADS_AT_ONCE = 8
"""Files of one episode uploaded concurrently (object stores answer each request after a round trip)."""
METADATA = "zarr.json"


class ObjectFiles:
    """The files of the store at ``url`` (``s3://bucket/prefix``).

    Not fork-safe: obstore's tokio runtime hangs in a forked child (a DataLoader worker must be
    started another way, see :func:`doorpass.services.trainer.data.batches`).
    """

    fork_safe = False

    def __init__(self, url: str) -> None:
        self.where = S3Location.parse(url)
        self.location = self.where.url
        self._s3 = connect(self.where)
        self._known: set[tuple[str, str]] = set()
        """(group, key) pairs seen committed: committed episodes never change or go away."""

    def zarr_store(self) -> ObjectStore:
        return ObjectStore(self._s3, read_only=True)

    def read(self, path: str) -> bytes | None:
        with translated(self.where):
            try:
                return obstore.get(self._s3, path).bytes().to_bytes()
            except MISSING as error:
                if bucket_missing(error):
                    raise
                return None

    def read_range(self, path: str, offset: int, length: int) -> bytes:
        with translated(self.where):
            return obstore.get_range(self._s3, path, start=offset, length=length).to_bytes()

    def read_tail(self, path: str, length: int) -> bytes:
        with translated(self.where):
            return obstore.get(self._s3, path, options={"range": {"suffix": length}}).bytes().to_bytes()

    def committed(self, group: str) -> list[str]:
        with translated(self.where):
            listing = obstore.list_with_delimiter(self._s3, group)
        keys = [prefix.rsplit("/", 1)[-1] for prefix in listing["common_prefixes"]]
        return [key for key in keys if not key.startswith(".") and self.is_committed(group, key)]

    def is_committed(self, group: str, key: str) -> bool:
        if (group, key) in self._known:
            return True
        with translated(self.where):
            try:
                obstore.head(self._s3, f"{group}/{key}/{METADATA}")
            except MISSING as error:
                if bucket_missing(error):
                    raise
                return False
        self._known.add((group, key))
        return True

    def commit(self, group: str, key: str, files: dict[str, bytes]) -> bool:
        with translated(self.where):
            if not self._claim(key):
                return False  # a live writer is committing this key
            try:
                if self._committed_anywhere(key):
                    return False  # finished by the writer whose claim we took over
                self._clear(key)
                target = f"{group}/{key}"
                chunks = [(f"{target}/{path}", data) for path, data in files.items() if path != METADATA]
                with ThreadPoolExecutor(UPLOADS_AT_ONCE) as uploads:
                    list(uploads.map(lambda item: obstore.put(self._s3, *item), chunks))
                obstore.put(self._s3, f"{target}/{METADATA}", files[METADATA])  # the completion record
                self._known.add((group, key))
                return True
            except BaseException:
                with contextlib.suppress(BaseError):  # invisible anyway; the next claimant clears what stays
                    self._clear(key)
                raise
            finally:
                obstore.delete(self._s3, f"{STAGING}/{key}")

    def stored_bytes(self) -> int:
        with translated(self.where):
            return sum(meta["size"] for batch in obstore.list(self._s3) for meta in batch)

    def check_creatable(self) -> None:
        with translated(self.where):
            listing = obstore.list_with_delimiter(self._s3)
        names = {meta["path"] for meta in listing["objects"]} | set(listing["common_prefixes"])
        # Only the store's own groups and no root yet: another writer is creating the store now.
        if METADATA not in names and names - set(GROUPS):
            raise StoreError(f"{self.location} holds objects and is not a doorpass episode store")

    def create(self, files: dict[str, bytes]) -> None:
        self.check_creatable()
        with translated(self.where):
            for path, data in files.items():
                if path != METADATA:
                    obstore.put(self._s3, path, data)  # empty groups' metadata: the same bytes from any writer
            try:
                obstore.put(self._s3, METADATA, files[METADATA], mode="create")
            except AlreadyExistsError:
                pass  # another writer created the store first; keep its root

    def remove_abandoned(self) -> None:
        """Clear the chunks and claims of writers that died mid-commit (on this host, or long ago)."""
        with translated(self.where):
            listing = obstore.list_with_delimiter(self._s3, STAGING)
            for meta in listing["objects"]:
                key = meta["path"].rsplit("/", 1)[-1]
                if key == METADATA:
                    continue
                claim = self._read_claim(key)
                if claim is not None and _abandoned(claim[0]) and self._claim(key):
                    try:
                        if not self._committed_anywhere(key):
                            self._clear(key)
                    finally:
                        obstore.delete(self._s3, f"{STAGING}/{key}")

    # -- claims ---------------------------------------------------------------------------------

    def _claim(self, key: str) -> bool:
        """Claim ``key`` for this process: create its claim, or take over an abandoned one."""
        path = f"{STAGING}/{key}"
        mine = json.dumps({"host": socket.gethostname(), "pid": os.getpid(), "claimed": time.time()}).encode()
        for _ in range(2):  # a claim released between our two requests: try to create it once more
            try:
                obstore.put(self._s3, path, mine, mode="create")
                return True
            except AlreadyExistsError:
                pass
            claim = self._read_claim(key)
            if claim is None:
                continue
            owner, e_tag = claim
            if not _abandoned(owner):
                return False
            try:
                obstore.put(self._s3, path, mine, mode={"e_tag": e_tag})
                return True
            except PreconditionError:
                return False  # another writer took it over first
        return False

    def _read_claim(self, key: str) -> tuple[dict[str, Any], str] | None:
        """The owner record and ETag of the claim on ``key``, or ``None`` if there is none."""
        try:
            got = obstore.get(self._s3, f"{STAGING}/{key}")
            owner, e_tag = json.loads(got.bytes().to_bytes()), got.meta["e_tag"]
        except MISSING:
            return None
        except json.JSONDecodeError:
            owner, e_tag = {}, got.meta["e_tag"]
        return (owner if isinstance(owner, dict) else {}), e_tag  # not one of ours: taken as abandoned

    def _committed_anywhere(self, key: str) -> bool:
        return self.is_committed(EPISODES, key) or self.is_committed(FAILED, key)

    def _clear(self, key: str) -> None:
        """Delete every object a previous writer left under ``episodes/<key>/`` and ``failed/<key>/``."""
        for group in (EPISODES, FAILED):
            paths = [meta["path"] for batch in obstore.list(self._s3, f"{group}/{key}/") for meta in batch]
            if paths:
                obstore.delete(self._s3, paths)


def _abandoned(owner: dict[str, Any]) -> bool:
    """Whether the writer that made claim ``owner`` is gone: a dead process here, or a stale claim."""
    if owner.get("host") == socket.gethostname() and isinstance(owner.get("pid"), int):
        if not process_alive(owner["pid"]):
            return True
    return time.time() - float(owner.get("claimed", 0.0)) > CLAIM_LEASE_SECONDS
