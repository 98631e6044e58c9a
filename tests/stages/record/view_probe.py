"""Run in a network namespace with only loopback (`test_view`): a live view stage serving on 127.0.0.1,
a client that connects, sees the channels advertised and subscribes, and the message that arrives.
Prints one JSON line: what the client saw."""

from __future__ import annotations

import json
import time

from pipeline.stage import StageContext
from stages.record.view import Viewer
from tests.stages.builders import goal, path
from tests.stages.record.wsclient import FoxgloveClient


def main() -> None:
    params = {"channels": {"goal": {"kind": "slot", "convert": "goal"}, "path": {"kind": "slot", "convert": "path"}},
              "port": 0, "max_hz": 1000}
    ctx = StageContext.for_test(Viewer, params)
    viewer = Viewer()
    viewer.ctx = ctx
    viewer.setup(ctx)
    port = viewer.server.port
    seen: dict = {"port": port, "bound": []}
    try:
        with open("/proc/net/tcp") as f:  # where the server listens: 127.0.0.1 (0100007F) only
            seen["bound"] = sorted({line.split()[1].split(":")[0] for line in f.readlines()[1:]
                                    if int(line.split()[1].split(":")[1], 16) == port and line.split()[3] == "0A"})
        viewer.step({"goal": goal("point", gid=1, x=1.0, z=2.0), "path": path([(0, 0), (1, 1)])})
        client = FoxgloveClient(port)
        seen["protocol"] = client.protocol
        seen["server_info"] = client.next_json().get("op")
        deadline = time.monotonic() + 5
        while "/goal/pose" not in client.channels and time.monotonic() < deadline:
            client.next_json()
        seen["advertised"] = {t: c.get("schemaName") for t, c in client.channels.items()}
        client.subscribe("/goal/pose")
        time.sleep(0.3)  # the server takes the subscription in before the next message
        g = goal("point", gid=2, x=3.0, z=4.0)
        g.seq = 2
        viewer.step({"goal": g})
        sub, _, payload = client.next_message()
        seen["message"] = {"sub": sub, "bytes": len(payload), "world": b"world" in payload}
        client.close()
    finally:
        viewer.teardown()
    print(json.dumps(seen))


if __name__ == "__main__":
    main()
