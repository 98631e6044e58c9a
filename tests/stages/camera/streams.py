"""Stream cases for the camera, run inside a network namespace that has only loopback:

    unshare --net sh -c 'ip link set lo up && exec python -m tests.stages.camera.streams CASE'

`silent`: a server that accepts and never answers (the open times out); `stall`: an MJPEG-over-HTTP
server (multipart/x-mixed-replace, as IP cameras serve it) that sends FRAMES frames at 20 fps on its
first connection, then keeps it open and sends nothing, and never answers another (so the source's
reopening fails too). Each prints one JSON line of what the stage did.
"""

from __future__ import annotations

import json
import logging
import socket
import sys
import threading
import time

import cv2

from pipeline.errors import UserError
from stages.camera.stage import CameraStage
from tests.stages.camera.video import frame_image, index_of

FRAMES = 20


class Recorder(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def server(mjpeg: bool) -> tuple[str, threading.Event]:
    """A URL on 127.0.0.1 and the event that lets its connections close."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(4)
    done = threading.Event()
    served = []

    def handle(conn: socket.socket) -> None:
        with conn:
            if mjpeg and not served:
                served.append(conn)
                conn.recv(4096)
                conn.sendall(b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n")
                for i in range(FRAMES):
                    jpg = cv2.imencode(".jpg", frame_image(i))[1].tobytes()
                    conn.sendall(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n" % len(jpg)
                                 + jpg + b"\r\n")
                    time.sleep(0.05)
            done.wait()  # then silence, the connection held open

    def accept() -> None:
        while True:
            conn, _ = sock.accept()
            threading.Thread(target=handle, args=(conn,), daemon=True).start()

    threading.Thread(target=accept, daemon=True).start()
    return f"http://127.0.0.1:{sock.getsockname()[1]}/video.mjpg", done


def silent() -> dict:
    url, _ = server(mjpeg=False)
    t0 = time.monotonic()
    try:
        CameraStage.for_test({"source": url, "open_timeout_s": 1.0}, name="camera").teardown()
        error = None
    except UserError as exc:
        error = str(exc)
    return {"url": url, "error": error, "seconds": time.monotonic() - t0}


def stall() -> dict:
    url, done = server(mjpeg=True)
    stage = CameraStage.for_test({"source": url, "width": 80, "height": 60, "open_timeout_s": 2.0, "stall_s": 1.0},
                                 name="camera")
    warnings = Recorder()
    stage.ctx.log.addHandler(warnings)
    frames, error, t0 = [], None, time.monotonic()
    try:
        while time.monotonic() - t0 < 15:
            try:
                out = stage.step({})
            except RuntimeError as exc:
                error = str(exc)
                break
            if out is not None:
                f = out["frames"]
                frames.append({"index": f.meta.index, "picture": index_of(f.arrays["rgb"]), "stamp_s": f.meta.stamp_s,
                               "dropped": f.meta.dropped})
            time.sleep(0.005)
        silent_s = stage.source.silent_for()
        failures = stage.source.failures
    finally:
        done.set()
        stage.teardown()
    return {"url": url, "frames": frames, "error": error, "warnings": warnings.lines, "failures": failures,
            "silent_s": silent_s, "started_at": stage.source.started_at, "results": stage.ctx.results["fields"]}


if __name__ == "__main__":
    print(json.dumps({"silent": silent, "stall": stall}[sys.argv[1]]()))
