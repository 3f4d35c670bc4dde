"""The shared memo of robot motions: the store service, its storage, the client, stats, roadmap."""

from ._client import MAX_GRID, MemoClient
from ._columns import EntryColumns, FlatLookup, max_batch
from ._counters import Counters
from ._errors import (
    JournalError,
    MemoError,
    MemoRequestError,
    NoPathError,
    RegistryError,
    StorageError,
    StoreUnavailableError,
)
from ._journal import Journal
from ._messages import (
    MAX_KEYS,
    MAX_OBSERVATIONS,
    MAX_SCAN,
    MEMO_VERSION,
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
from ._registry import Registration, RobotRegistry
from ._roadmap import Roadmap, segment_cells
from ._service import ROBOT_VERBS, SPACE_VERBS, MemoService
from ._space import SpaceSpec, space_name
from ._stats import format_stats, query_stats, stats_body, wait_for_store
from ._storage import SCHEMA_VERSION, MemoStorage, SpaceTotals

__all__ = [
    "MAX_GRID",
    "MAX_KEYS",
    "MAX_OBSERVATIONS",
    "MAX_SCAN",
    "MEMO_VERSION",
    "ROBOT_VERBS",
    "SCHEMA_VERSION",
    "SPACE_VERBS",
    "Counters",
    "Entries",
    "Entry",
    "EntryColumns",
    "FlatLookup",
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
    "Registration",
    "RegistryError",
    "Report",
    "ReportAck",
    "Roadmap",
    "RobotRegistry",
    "Scan",
    "SpaceInfo",
    "SpaceSpec",
    "SpaceTotals",
    "StatsReply",
    "StatsRequest",
    "StorageError",
    "StoreUnavailableError",
    "format_stats",
    "max_batch",
    "query_stats",
    "request",
    "segment_cells",
    "space_name",
    "stats_body",
    "wait_for_store",
]
