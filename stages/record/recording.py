"""Reading back what the recorder wrote: the pipeline channels an MCAP file holds, and their messages."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from pipeline.errors import UserError
from shm.cell import Message
from stages.record import raw


class Recording:
    """An MCAP file's raw pipeline channels (`stages.record.raw`): their layouts, and their messages
    in the order they were published. Every problem with the file is a one-line `UserError` naming it."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        except FileNotFoundError:
            raise UserError(f"{path}: no such file") from None
        except OSError as exc:
            raise UserError(f"{path}: cannot read: {exc.strerror}") from None
        try:
            self.reader = make_reader(self._file)
            summary = self.reader.get_summary()
            if summary is None:
                raise UserError(f"{path}: an MCAP file without its summary (cut short while being written?)")
            self.layouts: dict[str, raw.Layout] = {}
            self._topics: dict[int, str] = {}
            for cid, ch in summary.channels.items():
                schema = summary.schemas.get(ch.schema_id)
                if schema is None or schema.name != raw.SCHEMA_NAME or not ch.topic.startswith(raw.TOPIC_PREFIX):
                    continue
                layout = raw.parse_layout(schema.data)
                self.layouts[layout.channel] = layout
                self._topics[cid] = layout.channel
            stats = summary.statistics
            self.counts = {name: (stats.channel_message_counts.get(cid, 0) if stats else 0)
                           for cid, name in self._topics.items()}
        except UserError:
            self.close()
            raise
        except (McapError, raw.RawFormatError, ValueError, EOFError, OSError) as exc:
            self.close()
            raise UserError(f"{path}: not a recording this runtime can read ({type(exc).__name__}: {exc})") from None
        if not self.layouts:
            self.close()
            raise UserError(f"{path}: holds no pipeline channels (no {raw.SCHEMA_NAME} topics: was it written by "
                            "`run --record`?)")

    def messages(self, channels: list[str] | None = None) -> Iterator[tuple[str, Message]]:
        """(channel, message) of the given channels (default: all), in the order of their stamps."""
        wanted = [raw.topic_of(c) for c in (channels if channels is not None else self.layouts)]
        try:
            for _, ch, msg in self.reader.iter_messages(topics=wanted, log_time_order=True):
                name = self._topics[ch.id]
                yield name, raw.decode(msg.data, self.layouts[name].arrays)
        except (McapError, ValueError, EOFError) as exc:
            raise UserError(f"{self.path}: a damaged message ({type(exc).__name__}: {exc})") from None

    def close(self) -> None:
        self._file.close()
