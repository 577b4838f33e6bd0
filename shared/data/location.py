"""Where a store lives: a local directory, or ``s3://bucket/prefix`` on S3-compatible object storage.

Every command that takes ``--store`` takes either form; :func:`store_location` is what a command
records (an absolute path, or the URL as given less a trailing ``/``), so a run names its store the
same way from any working directory.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from doorpass.data.schema import StoreError

S3_SCHEME = "s3://"


def is_object_url(location: str | os.PathLike[str]) -> bool:
    """Whether ``location`` names a store on object storage (``s3://...``) rather than a directory."""
    return str(location).startswith(S3_SCHEME)


def store_location(location: str | os.PathLike[str]) -> str:
    """The canonical name of a store: ``s3://bucket/prefix`` unchanged (less a trailing ``/``), or
    the absolute path of a local directory."""
    if is_object_url(location):
        return S3Location.parse(str(location)).url
    return str(Path(location).resolve())


@dataclass(frozen=True)
class S3Location:
    """A store on object storage: ``bucket`` and the key ``prefix`` (no leading or trailing ``/``;
    empty for a store at the bucket's root)."""

    bucket: str
    prefix: str

    @classmethod
    def parse(cls, url: str) -> "S3Location":
        """``s3://bucket/prefix`` -> its parts; :class:`StoreError` naming a URL without a bucket."""
        bucket, _, prefix = url[len(S3_SCHEME) :].partition("/")
        if not bucket:
            raise StoreError(f"store URL {url} names no bucket: write s3://BUCKET/PREFIX")
        return cls(bucket, prefix.strip("/"))

    @property
    def url(self) -> str:
        return f"{S3_SCHEME}{self.bucket}/{self.prefix}" if self.prefix else f"{S3_SCHEME}{self.bucket}"
