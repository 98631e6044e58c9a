"""What `Slot` and `Ring` share: the writer side (loans), a reader entry, and teardown."""

from __future__ import annotations

from typing import Self

from shm.loan import LoanWriter


class Endpoint(LoanWriter):
    _reader: int | None

    def close(self) -> None:
        """Give back this process's reader entry and writer role and unmap; idempotent."""
        if self._reader is not None:
            self.seg.release_reader(self._reader)
            self._reader = None
        if self._seq is not None:
            self.release_writer()
        self.cells.drop_views()
        self.seg.close()

    def unlink(self) -> None:
        """Remove the channel from /dev/shm (mappings stay valid until closed)."""
        self.seg.unlink()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        """The creator unlinks on leaving the block; everyone closes."""
        if self.seg.owner:
            self.unlink()
        self.close()
