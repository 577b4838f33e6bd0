"""Episodes and the episode store: the in-memory record of a rollout and its zarr v3 home, in a
directory or on S3-compatible object storage (``s3://bucket/prefix``).

``Episode``/``EpisodeMeta`` are what the expert produces; :class:`EpisodeStore` keeps them (writers
add whole episodes, readers list and slice them while the store grows). ``docs/store.md`` gives
the on-disk layout for readers without doorpass.
"""

from doorpass.data.episode import Episode, EpisodeMeta
from doorpass.data.schema import (
    SCHEMA_VERSION,
    StoreError,
    StoreMismatchError,
    StoreShapes,
    episode_key,
    parse_key,
)
from doorpass.data.store import EpisodeStore, StoreFullError, WriteResult

__all__ = [
    "SCHEMA_VERSION",
    "Episode",
    "EpisodeMeta",
    "EpisodeStore",
    "StoreError",
    "StoreFullError",
    "StoreMismatchError",
    "StoreShapes",
    "WriteResult",
    "episode_key",
    "parse_key",
]
