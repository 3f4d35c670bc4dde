"""Memo statistics: what the store reports per space and in total, and how it is shown.

Per space and in total: lookups, hits, misses, recall (= hits / lookups), entries,
capacity, memory_used (= entries / capacity), physical, virtual and sync moves, robot time,
compute time, the estimated robot time without the memo (every look-up a physical move) and
the speed-up (= estimated / actual, actual = robot time + compute time), as in Table 4 of
seed 000; and the disagreements, observations that contradicted what the memo held. Ratios
are ``None`` while their denominator is zero.
"""

from __future__ import annotations

import time
from typing import Any

from schemas import Keys

from ._counters import Counters
from ._errors import StoreUnavailableError
from ._messages import StatsReply, StatsRequest
from ._query import request
from ._storage import SpaceTotals

__all__ = ["format_stats", "query_stats", "stats_body", "wait_for_store"]


def _ratio(numerator: float, denominator: float) -> float | None:
    return numerator / denominator if denominator else None


def _figures(counters: Counters, entries: int, observations: int, capacity: int | None,
             disagreements: int) -> dict[str, Any]:
    actual = counters.robot_time_s + counters.compute_s
    return {
        "lookups": counters.lookups, "hits": counters.hits, "misses": counters.misses,
        "recall": _ratio(counters.hits, counters.lookups),
        "entries": entries, "observations": observations, "capacity": capacity,
        "memory_used": _ratio(entries, capacity or 0), "disagreements": disagreements,
        "physical_moves": counters.physical_moves, "virtual_moves": counters.virtual_moves,
        "sync_moves": counters.sync_moves, "robot_time_s": counters.robot_time_s,
        "compute_s": counters.compute_s, "actual_time_s": actual,
        "estimated_time_without_memo_s": counters.estimated_time_without_memo_s,
        "speedup": _ratio(counters.estimated_time_without_memo_s, actual),
    }


def stats_body(spaces: list[SpaceTotals]) -> dict[str, Any]:
    """The statistics object: ``{"totals": {...}, "spaces": {name: {...}}}``."""
    per_space = {}
    for t in spaces:
        spec = t.spec
        per_space[spec.name] = {
            "model": spec.model, "world": spec.world, "calibration": spec.calibration,
            "physical": spec.physical,
            **_figures(t.counters, t.entries, t.observations, spec.capacity,
                       t.disagreements)}
    total = Counters()
    for t in spaces:
        total = total + t.counters
    capacity = sum(t.spec.capacity for t in spaces)
    totals = {"spaces": len(spaces), **_figures(total, sum(t.entries for t in spaces),
                                                sum(t.observations for t in spaces), capacity,
                                                sum(t.disagreements for t in spaces))}
    return {"totals": totals, "spaces": per_space}


def query_stats(session: Any, keys: Keys | None = None, space: str | None = None,
                timeout_s: float = 5.0) -> dict[str, Any]:
    """Ask the store for its statistics (all spaces, or one); the object ``stats --json``
    prints. Raises :class:`StoreUnavailableError` when no store answers."""
    keys = keys or Keys()
    payload = request(session, keys.memo_stats(), StatsRequest(space or "").encode(), timeout_s)
    return StatsReply.decode(payload).body


def wait_for_store(session: Any, keys: Keys | None = None, timeout_s: float = 10.0
                   ) -> dict[str, Any]:
    """Poll the store's statistics until it answers (a store just started); returns them."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return query_stats(session, keys, timeout_s=1.0)
        except StoreUnavailableError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.05)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100.0 * value:.3f} %"


def _times(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}x"


def _block(title: str, s: dict[str, Any]) -> list[str]:
    return [
        title,
        f"  lookups {s['lookups']}  hits {s['hits']}  misses {s['misses']}  "
        f"recall {_pct(s['recall'])}",
        f"  entries {s['entries']} of {s['capacity']}  memory used {_pct(s['memory_used'])}  "
        f"observations {s['observations']}  disagreements {s.get('disagreements', 0)}",
        f"  moves: physical {s['physical_moves']}  virtual {s['virtual_moves']}  "
        f"sync {s['sync_moves']}",
        f"  robot time {s['robot_time_s']:.1f} s  compute {s['compute_s']:.1f} s  "
        f"estimated without memo {s['estimated_time_without_memo_s']:.1f} s  "
        f"speed-up {_times(s['speedup'])}",
    ]


def format_stats(body: dict[str, Any]) -> str:
    """The statistics as text, one block per space then the totals."""
    lines: list[str] = []
    for name, s in sorted(body["spaces"].items()):
        kind = "physical" if s["physical"] else "simulated"
        lines += _block(f"space {name} ({s['model']}, world {s['world']}, calibration "
                        f"{s['calibration']}, {kind})", s)
    lines += _block(f"total over {body['totals']['spaces']} space(s)", body["totals"])
    return "\n".join(lines)
