"""Shared-memory transport: named segments, latest-value slots and rings of numpy messages.

Knows bytes and arrays, not robots. See `Slot`, `Ring`, `MessageSpec` and `sweep_stale`.
"""

from shm.cell import Message
from shm.errors import (
    ChannelNotFound,
    LayoutMismatch,
    MessageError,
    ReadersFull,
    RingFullTimeout,
    SpecError,
    TransportError,
    WriterConflict,
)
from shm.layout import ArraySpec, MessageSpec
from shm.loan import Loan
from shm.ring import Ring
from shm.slot import Borrowed, Slot
from shm.sweep import list_objects, sweep_stale

__all__ = [
    "ArraySpec",
    "Borrowed",
    "ChannelNotFound",
    "LayoutMismatch",
    "Loan",
    "Message",
    "MessageError",
    "MessageSpec",
    "ReadersFull",
    "Ring",
    "RingFullTimeout",
    "Slot",
    "SpecError",
    "TransportError",
    "WriterConflict",
    "list_objects",
    "sweep_stale",
]
