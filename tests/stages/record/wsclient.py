"""A minimal client of the Foxglove WebSocket protocol, over a plain socket (RFC 6455 by hand: no
WebSocket package is installed): the handshake, whole frames, the `advertise` and `subscribe`
operations and binary message data. For the live view's test; loopback only."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
from typing import Any

PROTOCOLS = "foxglove.sdk.v1, foxglove.websocket.v1"
MESSAGE_DATA = 0x01  # the binary opcode of a message on a subscription


class FoxgloveClient:
    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 5.0):
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall((f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                           f"Sec-WebSocket-Protocol: {PROTOCOLS}\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("closed during the handshake")
            head += chunk
        head, self.buf = head.split(b"\r\n\r\n", 1)
        status = head.split(b"\r\n", 1)[0]
        if b" 101 " not in status + b" ":
            raise ConnectionError(f"handshake refused: {status!r}")
        self.protocol = next((line.split(b":", 1)[1].strip().decode() for line in head.split(b"\r\n")
                              if line.lower().startswith(b"sec-websocket-protocol:")), "")
        self.channels: dict[str, dict[str, Any]] = {}  # topic -> its advertisement

    def _read(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def frame(self) -> tuple[int, bytes]:
        """The next whole message: (opcode, payload); a ping is answered, continuations joined."""
        payload, first = b"", None
        while True:
            b0, b1 = self._read(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack(">H", self._read(2))[0]
            elif n == 127:
                n = struct.unpack(">Q", self._read(8))[0]
            mask = self._read(4) if b1 & 0x80 else None
            data = self._read(n)
            if mask:
                data = bytes(c ^ mask[i % 4] for i, c in enumerate(data))
            op = b0 & 0x0F
            if op == 0x9:  # ping
                self._send(0xA, data)
                continue
            first = op if first is None else first
            payload += data
            if b0 & 0x80:
                return first, payload

    def _send(self, op: int, data: bytes) -> None:
        mask = os.urandom(4)
        n = len(data)
        head = bytes([0x80 | op]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
        self.sock.sendall(head + mask + bytes(c ^ mask[i % 4] for i, c in enumerate(data)))

    def send_json(self, doc: dict[str, Any]) -> None:
        self._send(0x1, json.dumps(doc).encode())

    def next_json(self) -> dict[str, Any]:
        """The next text (JSON) operation; advertisements are kept in `channels`."""
        while True:
            op, data = self.frame()
            if op == 0x1:
                doc = json.loads(data)
                if doc.get("op") == "advertise":
                    self.channels.update({c["topic"]: c for c in doc["channels"]})
                return doc

    def subscribe(self, topic: str, sub_id: int = 1) -> None:
        self.send_json({"op": "subscribe", "subscriptions": [{"id": sub_id, "channelId": self.channels[topic]["id"]}]})

    def next_message(self) -> tuple[int, int, bytes]:
        """The next message on a subscription: (subscription id, log time ns, payload)."""
        while True:
            op, data = self.frame()
            if op == 0x2 and data and data[0] == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", data, 1)
                return sub, log_time, data[13:]
            if op == 0x1:
                doc = json.loads(data)
                if doc.get("op") == "advertise":
                    self.channels.update({c["topic"]: c for c in doc["channels"]})

    def close(self) -> None:
        self._send(0x8, struct.pack(">H", 1000))  # a closing handshake: normal closure
        self.sock.close()
