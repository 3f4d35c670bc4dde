"""The shared memo of robot motions: the store service, its storage, the client, stats, roadmap."""

from ._client import MAX_GRID, MemoClient
from ._counters import Counters
from ._errors import (
    JournalError,
    MemoError,
    MemoRequestError,
    NoPathError,
    StorageError,
    StoreUnavailableError,
)
from ._journal import Journal
from ._messages import (
    MAX_KEYS,
    MAX_OBSERVATIONS,
    MAX_SCAN,
    Entries,
    Entry,
    Lookup,
    MemoEvent,
    Observation,
    Observe,
    ObserveAck,
    OpenSpace,
    Report,
    ReportAck,
    Scan,
    SpaceInfo,
    StatsReply,
    StatsRequest,
)
from ._query import request
from ._roadmap import Roadmap, segment_cells
from ._service import SPACE_VERBS, MemoService
from ._space import SpaceSpec, space_name
from ._stats import format_stats, query_stats, stats_body, wait_for_store
from ._storage import SCHEMA_VERSION, MemoStorage, SpaceTotals

__all__ = [
    "MAX_GRID",
    "MAX_KEYS",
    "MAX_OBSERVATIONS",
    "MAX_SCAN",
    "SCHEMA_VERSION",
    "SPACE_VERBS",
    "Counters",
    "Entries",
    "Entry",
    "Journal",
    "JournalError",
    "Lookup",
    "MemoClient",
    "MemoError",
    "MemoEvent",
    "MemoRequestError",
    "MemoService",
    "MemoStorage",
    "NoPathError",
    "Observation",
    "Observe",
    "ObserveAck",
    "OpenSpace",
    "Report",
    "ReportAck",
    "Roadmap",
    "Scan",
    "SpaceInfo",
    "SpaceSpec",
    "SpaceTotals",
    "StatsReply",
    "StatsRequest",
    "StorageError",
    "StoreUnavailableError",
    "format_stats",
    "query_stats",
    "request",
    "segment_cells",
    "space_name",
    "stats_body",
    "wait_for_store",
]
