"""The supervisor's control socket: a Unix domain socket (mode 0600), one JSON line each way."""

from __future__ import annotations

import contextlib
import json
import os
import selectors
import socket
from pathlib import Path
from typing import Any

from pipeline.errors import UserError

MAX_REQUEST = 1 << 16


class ControlServer:
    def __init__(self, path: Path):
        self.path = path
        with contextlib.suppress(FileNotFoundError):
            path.unlink()
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        old = os.umask(0o177)
        try:
            self.sock.bind(str(path))
        finally:
            os.umask(old)
        os.chmod(path, 0o600)
        self.sock.listen(8)
        self.sock.setblocking(False)
        self.sel = selectors.DefaultSelector()
        self.sel.register(self.sock, selectors.EVENT_READ)

    def poll(self, timeout: float) -> list[tuple[socket.socket, dict[str, Any]]]:
        """Requests that arrived within `timeout` s, each with the connection to answer on."""
        out = []
        for _key, _ in self.sel.select(timeout):
            try:
                conn, _addr = self.sock.accept()
            except BlockingIOError:
                continue
            conn.settimeout(0.2)  # a silent client must not stall the supervisor's loop
            try:
                data = b""
                while not data.endswith(b"\n") and len(data) < MAX_REQUEST:
                    chunk = conn.recv(4096)
                    if not chunk:
                        break
                    data += chunk
                req = json.loads(data)
                if not isinstance(req, dict):
                    raise ValueError("request must be a JSON object")
            except (OSError, ValueError) as exc:
                self.reply(conn, {"ok": False, "error": f"bad request: {exc}"})
                continue
            out.append((conn, req))
        return out

    @staticmethod
    def reply(conn: socket.socket, doc: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):
            conn.sendall(json.dumps(doc).encode() + b"\n")
        conn.close()

    def close(self) -> None:
        self.sel.close()
        self.sock.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()


def request(run_dir: Path, doc: dict[str, Any], timeout: float = 10.0) -> dict[str, Any]:
    """Send one request to the supervisor of `run_dir` and return its answer."""
    path = run_dir / "control.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    sock.settimeout(timeout)
    try:
        sock.connect(str(path))
    except (FileNotFoundError, ConnectionRefusedError):
        raise UserError(f"{run_dir}: no supervisor is running there (no {path.name})") from None
    try:
        sock.sendall(json.dumps(doc).encode() + b"\n")
        data = b""
        while not data.endswith(b"\n"):
            chunk = sock.recv(65536)
            if not chunk:
                break
            data += chunk
    except TimeoutError:
        raise UserError(f"{run_dir}: the supervisor did not answer within {timeout:g} s") from None
    finally:
        sock.close()
    if not data:
        raise UserError(f"{run_dir}: the supervisor closed the connection without an answer")
    return json.loads(data)
