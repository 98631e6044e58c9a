"""Errors a user can cause (a bad graph file, a bad argument): printed as one line, never a traceback."""

from __future__ import annotations


class UserError(Exception):
    """A mistake in what the user gave us; its text is the whole message."""


class GraphError(UserError):
    """A graph file is invalid: names the file, the field path and what was expected."""

    def __init__(self, file: str, path: str, message: str):
        self.file, self.path, self.message = file, path, message
        super().__init__(f"{file}: {path}: {message}" if path else f"{file}: {message}")
