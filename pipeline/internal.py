"""The runtime's own channels, one set per stage process: status, control and trace.

Names start with '_', which graph files may not use: `_st-<stage>-<gen>` (the stage's status and
heartbeat, written by the stage), `_ctl-<stage>-<gen>` (commands, written by the supervisor) and
`_tr-<stage>-<gen>` (batches of trace spans, a ring the supervisor drains).
"""

from __future__ import annotations

from shm import ArraySpec, MessageSpec

SPAN_FIELDS = ("start_ns", "end_ns", "in_seq", "in_stamp_ns", "out_seq", "flags", "missed_before", "gen")
SPANS_PER_BATCH = 256
TRACE_DEPTH = 64
FLAG_BUDGET_MISS = 1
FLAG_NO_INPUT = 2

STATUS_SPEC = MessageSpec((), meta_max=4096)
CONTROL_SPEC = MessageSpec((), meta_max=1024)
TRACE_SPEC = MessageSpec((ArraySpec("spans", "int64", (SPANS_PER_BATCH, len(SPAN_FIELDS))),), meta_max=256)


def status_channel(stage: str, gen: int) -> str:
    return f"_st-{stage}-{gen}"


def control_channel(stage: str, gen: int) -> str:
    return f"_ctl-{stage}-{gen}"


def trace_channel(stage: str, gen: int) -> str:
    return f"_tr-{stage}-{gen}"
