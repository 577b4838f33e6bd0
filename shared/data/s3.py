"""The connection to an S3-compatible object store, configured the way AWS tools are, and its errors
as one line each.

Credentials, endpoint and region come from the usual environment variables (``AWS_ACCESS_KEY_ID``,
``AWS_SECRET_ACCESS_KEY``, ``AWS_SESSION_TOKEN``, ``AWS_ENDPOINT_URL_S3`` or ``AWS_ENDPOINT_URL``,
``AWS_REGION`` or ``AWS_DEFAULT_REGION``), read by ``obstore`` (the Rust ``object_store`` crate),
which zarr's :class:`zarr.storage.ObjectStore` wraps. An ``http://`` endpoint (a server on the
local network, MinIO, a test server) is allowed without further setting.
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterator
from datetime import timedelta

from obstore.exceptions import BaseError, NotFoundError, PermissionDeniedError, UnauthenticatedError
from obstore.store import S3Store

from doorpass.data.location import S3Location
from doorpass.data.schema import StoreError

CONNECT_TIMEOUT = "5s"
REQUEST_TIMEOUT = "120s"
"""Whole-request limit: a shard (64 frames of one camera, a few MB) on a slow link."""
MISSING = (NotFoundError, FileNotFoundError)
"""What obstore raises for an object that does not exist (``get`` raises the built-in one)."""
RETRIES = {"max_retries": 3, "retry_timeout": timedelta(seconds=20)}
"""Transient failures (5xx, dropped connections) are retried; an unreachable endpoint fails in seconds."""

# What S3 calls each refusal, and the line a user reads for it.
_CODES = {
    "InvalidAccessKeyId": "the access key (AWS_ACCESS_KEY_ID) is not known to the object store",
    "SignatureDoesNotMatch": "the secret key (AWS_SECRET_ACCESS_KEY) does not match the access key",
    "InvalidToken": "the session token (AWS_SESSION_TOKEN) is not valid",
    "ExpiredToken": "the session token (AWS_SESSION_TOKEN) has expired",
    "AccessDenied": "access denied by the object store's policy",
    "NoSuchBucket": "the bucket does not exist",
}


def endpoint() -> str | None:
    """The endpoint URL from the environment (``AWS_ENDPOINT_URL_S3`` before ``AWS_ENDPOINT_URL``),
    or ``None`` for AWS itself."""
    return os.environ.get("AWS_ENDPOINT_URL_S3") or os.environ.get("AWS_ENDPOINT_URL") or None


def connect(where: S3Location) -> S3Store:
    """An obstore client for the keys under ``where.prefix`` of ``where.bucket``; sends no request."""
    url = endpoint()
    client = {"connect_timeout": CONNECT_TIMEOUT, "timeout": REQUEST_TIMEOUT}
    if url is not None and url.startswith("http://"):
        client["allow_http"] = True
    return S3Store(
        where.bucket,
        prefix=where.prefix or None,
        client_options=client,
        retry_config=RETRIES,  # type: ignore[arg-type]
    )


def one_line(error: BaseError, where: S3Location) -> str:
    """What went wrong talking to the store at ``where``, as one line a user can act on."""
    text = str(error)
    code = re.search(r"<Code>(\w+)</Code>", text)
    place = f"{where.url} ({endpoint() or 'AWS S3'})"
    if code and code.group(1) in _CODES:
        reason = _CODES[code.group(1)]
        if code.group(1) == "NoSuchBucket":
            reason = f"bucket '{where.bucket}' does not exist"
        return f"cannot use store {place}: {reason}"
    if "error sending request" in text or ("connect" in text.lower() and "timed out" in text.lower()):
        return f"cannot reach the object store at {endpoint() or 'AWS S3'} for {where.url}: no connection"
    if isinstance(error, (PermissionDeniedError, UnauthenticatedError)):
        return f"cannot use store {place}: access denied"
    status = re.search(r"status code: (\d{3}[^:]*)", text)
    detail = f"the server answered {status.group(1).strip()}" if status else text.splitlines()[0][:200]
    return f"cannot use store {place}: {detail}"


@contextlib.contextmanager
def translated(where: S3Location) -> Iterator[None]:
    """Turn an obstore error inside the block into a :class:`StoreError` of one line.

    Only a missing *object* passes through, as :data:`MISSING` (callers ask for objects that may
    not exist); a missing bucket is reported as such.
    """
    try:
        yield
    except MISSING as error:
        if bucket_missing(error):
            raise StoreError(one_line(error, where)) from None
        raise
    except BaseError as error:
        raise StoreError(one_line(error, where)) from None


def bucket_missing(error: Exception) -> bool:
    """Whether a "not found" ``error`` is about the bucket rather than one object in it."""
    return "<Code>NoSuchBucket</Code>" in str(error)
