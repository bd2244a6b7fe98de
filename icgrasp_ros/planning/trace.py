"""The record of one plan: per stage, the grasps that came in and went out, those it dropped by
reason, and the time it took (``PlanTrace``).

A stage that makes grasps (the flow) counts them as come in: for every stage and plan,
``grasps_in == grasps_out + sum(dropped.values())``. Stages that only read or set the scene
(the cloud, the context, the encoding) pass 0 in and 0 out. ``flagged`` counts grasps a stage
kept but marked, by reason (a grasp that still collides is ranked last, not dropped).
``notes`` holds what a stage decided, in words (which steering a plan took, and why).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from typing import Iterator

import numpy as np


@dataclass
class StageRecord:
    """One stage of one plan: ``grasps_in`` = ``grasps_out`` + dropped, ``ms`` wall time."""

    name: str
    grasps_in: int = 0
    grasps_out: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    flagged: dict[str, int] = field(default_factory=dict)
    ms: float = 0.0
    notes: dict[str, str | float] = field(default_factory=dict)

    def add(self, count: int) -> None:
        """Count ``count`` grasps the stage made (they come in with those it was given)."""
        self.grasps_in += int(count)

    def drop(self, reason: str, count: int) -> None:
        """Count ``count`` grasps dropped for ``reason`` (nothing if 0)."""
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(count)

    def note(self, key: str, value: str | float) -> None:
        """Record what the stage decided under ``key``."""
        self.notes[key] = value

    def flag(self, reason: str, count: int) -> None:
        """Count ``count`` kept grasps marked for ``reason`` (nothing if 0)."""
        if count:
            self.flagged[reason] = self.flagged.get(reason, 0) + int(count)


@dataclass
class PlanTrace:
    """The stages of one plan, in the order they ran."""

    stages: list[StageRecord] = field(default_factory=list)

    @contextmanager
    def stage(self, name: str) -> Iterator[StageRecord]:
        """Time the block as stage ``name`` and keep its record (also if it raises)."""
        record = StageRecord(name)
        start = time.perf_counter()
        try:
            yield record
        finally:
            record.ms = 1000.0 * (time.perf_counter() - start)
            self.stages.append(record)

    def __getitem__(self, name: str) -> StageRecord:
        """The record of stage ``name``; KeyError if it did not run."""
        for record in self.stages:
            if record.name == name:
                return record
        raise KeyError(f"stage {name!r} is not in this plan (stages: {self.names()})")

    def names(self) -> list[str]:
        return [r.name for r in self.stages]

    def as_dicts(self) -> list[dict]:
        """The records as plain dicts (JSON-ready)."""
        return [asdict(r) for r in self.stages]

    def table(self) -> str:
        """The records as a fixed-width text table, one row per stage."""
        rows = [("stage", "in", "out", "dropped", "flagged", "ms")]
        reasons = lambda d: ", ".join(f"{k} {v}" for k, v in d.items()) or "-"
        for r in self.stages:
            rows.append(
                (
                    r.name,
                    str(r.grasps_in),
                    str(r.grasps_out),
                    reasons(r.dropped),
                    reasons(r.flagged),
                    f"{r.ms:.1f}",
                )
            )
        widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
        return "\n".join(
            "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows
        )


def summarise(traces: list[PlanTrace]) -> dict[str, dict]:
    """Per stage name, over the plans that ran it: how many plans, the mean grasps in and out,
    the mean dropped and flagged by reason, and the median ms; in first-seen stage order."""
    records: dict[str, list[StageRecord]] = {}
    for trace in traces:
        for r in trace.stages:
            records.setdefault(r.name, []).append(r)
    return {name: _summary(rs) for name, rs in records.items()}


def _summary(records: list[StageRecord]) -> dict:
    n = len(records)
    by_reason = lambda key: {
        reason: sum(getattr(r, key).get(reason, 0) for r in records) / n
        for reason in dict.fromkeys(k for r in records for k in getattr(r, key))
    }
    return {
        "plans": n,
        "grasps_in": sum(r.grasps_in for r in records) / n,
        "grasps_out": sum(r.grasps_out for r in records) / n,
        "dropped": by_reason("dropped"),
        "flagged": by_reason("flagged"),
        "ms_p50": float(np.median([r.ms for r in records])),
    }
