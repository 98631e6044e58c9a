"""Errors of the shared-memory transport. Each message names the channel, field or value at fault."""


class TransportError(Exception):
    """Base class of every error the transport raises on purpose."""


class SpecError(TransportError, ValueError):
    """A message spec (array names, dtypes, shapes, metadata size) is outside the supported limits."""


class MessageError(TransportError, ValueError):
    """A message does not match its channel's spec; nothing was written."""


class ChannelNotFound(TransportError, FileNotFoundError):
    """No shared-memory segment exists under the requested name."""


class LayoutMismatch(TransportError):
    """A segment exists but its layout differs from what the attaching side expects."""


class WriterConflict(TransportError):
    """Another live process already holds the single writer role of a channel."""


class ReadersFull(TransportError):
    """Every reader entry of a channel is taken by a live reader."""


class RingFullTimeout(TransportError, TimeoutError):
    """A `block`-policy ring stayed full for longer than the writer's timeout."""
