"""A screenshot of a Rerun recording (`run --view FILE.rrd`) in Rerun's web viewer, taken by headless Chromium.

    python -m tools.screenshot_view docs/live_view.png RUN.rrd [--last 30] [--wait 120] [--size 1600x900]

Rerun's viewer (rerun-sdk's `rerun --serve-web`, bound to 127.0.0.1) serves the file and its wasm
viewer; Chromium (a development tool, not a dependency of the runtime: `apt-get install chromium`)
opens it with software WebGL (SwiftShader) and is driven over the DevTools protocol on a pipe (no
debugging port): wait, capture, save. As root it runs everything inside a network namespace of its
own with only the loopback interface up (`unshare --net`), so nothing leaves the machine.
`--last N` shows only the last of N equal parts of the `sim` timeline (`rerun rrd split`: each part
keeps the state it starts from): software WebGL ingests a whole episode's recording (100 MB here)
too slowly to be captured. The layout `--view` gives its files (`stages.record.rerun_sink.layout`)
is served first, as a blueprint file of its own: with a split part alone the viewer mostly kept its
automatic layout. The PNG is reduced to a palette of 256 colours (Pillow) when it is over 400 KB, to
stay small in the repository.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from urllib.parse import quote

GRPC_PORT, WEB_PORT = 9876, 9090
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--remote-debugging-pipe"]


class DevTools:
    """The Chrome DevTools protocol over `--remote-debugging-pipe` (fd 3: to the browser, fd 4: from it;
    each message JSON ended by a NUL byte)."""

    def __init__(self, to_browser: int, from_browser: int):
        self.w, self.r = os.fdopen(to_browser, "wb", buffering=0), os.fdopen(from_browser, "rb", buffering=0)
        self.next_id = 0
        self.buf = b""

    def call(self, method: str, session: str | None = None, timeout_s: float = 60.0, **params: object) -> dict:
        self.next_id += 1
        msg: dict = {"id": self.next_id, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        self.w.write(json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout_s
        while True:
            while b"\0" not in self.buf:
                if not select.select([self.r], [], [], max(0.0, end - time.monotonic()))[0]:
                    raise TimeoutError(f"chromium did not answer {method} in {timeout_s:g} s")
                chunk = self.r.read(1 << 20)
                if not chunk:
                    raise RuntimeError(f"chromium closed the DevTools pipe during {method}")
                self.buf += chunk
            raw, self.buf = self.buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})


def pipe_fds(to_browser: int, from_browser: int) -> None:
    """In the browser's process before its exec: its ends of the pipes as fd 3 and fd 4 (inheritable)."""
    import fcntl

    a, b = fcntl.fcntl(to_browser, fcntl.F_DUPFD, 10), fcntl.fcntl(from_browser, fcntl.F_DUPFD, 10)
    os.dup2(a, 3)
    os.dup2(b, 4)


def wait_http(url: str, timeout_s: float) -> None:
    import urllib.request

    end = time.monotonic() + timeout_s
    while True:
        try:
            urllib.request.urlopen(url, timeout=2).close()
            return
        except OSError:
            if time.monotonic() > end:
                raise
            time.sleep(0.3)


def screenshot(rrd: list[Path], out: Path, wait_s: float, width: int, height: int, chromium: str,
               every_s: float = 0.0) -> None:
    """Serve `rrd` with Rerun's web viewer on 127.0.0.1, open it in Chromium, wait `wait_s`, save a PNG
    (`every_s` > 0: also one that often while waiting, OUT-<seconds>.png, to see how long it takes)."""
    rerun = Path(sys.executable).with_name("rerun")
    server = subprocess.Popen([str(rerun), "--serve-web", "--bind", "127.0.0.1", "--port", str(GRPC_PORT),
                               "--web-viewer-port", str(WEB_PORT), *map(str, rrd)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    profile = tempfile.mkdtemp(prefix="screenshot-chromium-")
    to_r, to_w = os.pipe()
    from_r, from_w = os.pipe()
    browser = None
    try:
        wait_http(f"http://127.0.0.1:{WEB_PORT}/", 30)
        url = (f"http://127.0.0.1:{WEB_PORT}/?url=" + quote(f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy", safe=""))
        # the browser reads fd 3 and writes fd 4
        browser = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                                    f"--window-size={width},{height}", "about:blank"],
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                   close_fds=False, start_new_session=True,
                                   preexec_fn=lambda: pipe_fds(to_r, from_w))
        os.close(to_r)
        os.close(from_w)
        dt = DevTools(to_w, from_r)
        target = dt.call("Target.createTarget", url="about:blank")["targetId"]
        session = dt.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        dt.call("Emulation.setDeviceMetricsOverride", session, width=width, height=height, deviceScaleFactor=1,
                mobile=False)
        dt.call("Page.enable", session)
        dt.call("Page.navigate", session, url=url)
        out.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.monotonic()
        while every_s > 0 and time.monotonic() - t0 + every_s < wait_s:
            time.sleep(every_s)
            shot = out.with_name(f"{out.stem}-{time.monotonic() - t0:.0f}s.png")
            shot.write_bytes(base64.b64decode(dt.call("Page.captureScreenshot", session, timeout_s=120,
                                                      format="png")["data"]))
        time.sleep(max(0.0, wait_s - (time.monotonic() - t0)))  # the wasm viewer compiles, loads, draws
        png = base64.b64decode(dt.call("Page.captureScreenshot", session, timeout_s=120, format="png")["data"])
        out.write_bytes(png)
        dt.call("Browser.close")
    finally:
        for p in (browser, server):  # each a session of its own: `rerun` is a launcher of the viewer's binary
            if p is not None:
                stop_group(p)
        shutil.rmtree(profile, ignore_errors=True)


def stop_group(p: subprocess.Popen) -> None:
    """End the process group `p` leads (its children too), by signal then by force."""
    for sig in (signal.SIGTERM, signal.SIGKILL):  # the second for what the first left (a child)
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(10)
        time.sleep(0.5)


def shrink(path: Path, limit_kb: float = 400.0) -> None:
    """Over `limit_kb`: a palette PNG (256 colours, Pillow's median cut) if that is smaller (the viewer's
    flat panels keep; the camera's gradients band)."""
    from PIL import Image

    if path.stat().st_size <= limit_kb * 1e3:
        return
    img = Image.open(path).convert("RGB")
    small = path.with_suffix(".tmp.png")
    img.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(small, optimize=True)
    if small.stat().st_size < path.stat().st_size:
        small.replace(path)
    else:
        small.unlink()


def last_part(rrd: Path, parts: int, workdir: Path) -> Path:
    """The last of `parts` equal parts of `rrd`'s `sim` timeline, as a file of its own."""
    rerun = Path(sys.executable).with_name("rerun")
    subprocess.run([str(rerun), "rrd", "split", "--output-dir", str(workdir), "--timeline", "sim", "--num-parts",
                    str(parts), str(rrd)], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # named <stem>_<from>__<to>.rrd: the part that ends last
    return max(workdir.glob("*.rrd"), key=part_end)


def part_end(f: Path) -> float:
    """The end of a split part's span, from its name (`..._6_836666666s__13_639999999s.rrd`: 13.64 s)."""
    end = f.stem.rsplit("__", 1)[-1]
    scale = {"ns": 1e-9, "us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "min": 60.0, "h": 3600.0}
    return sum(float(num.replace("_", ".")) * scale[unit]
               for num, unit in re.findall(r"(\d+(?:_\d+)?)(ns|us|ms|min|s|m|h)", end))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("rrd", type=Path, nargs="+", help=".rrd files (and .rbl blueprints) shown together")
    ap.add_argument("--wait", type=float, default=120.0,
                    help="seconds the viewer gets to load and draw (default 120)")
    ap.add_argument("--size", default="1600x900", help="the window, WIDTHxHEIGHT (default 1600x900)")
    ap.add_argument("--last", type=int, default=1, metavar="N",
                    help="show only the last of N equal parts of the sim timeline (default 1: all of it)")
    ap.add_argument("--map-size", type=int, default=1000, metavar="PX",
                    help="serve first the layout `--view` gives a file whose map is PX pixels a side (default 1000, "
                         "the mapper's; 0: only the files' own)")
    ap.add_argument("--every", type=float, default=0.0, help="also a screenshot this often while waiting (seconds)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    ap.add_argument("--no-netns", action="store_true", help="do not enter a network namespace of its own")
    ap.add_argument("--full", action="store_true", help="keep the PNG as captured (no palette, whatever its size)")
    args = ap.parse_args(argv)
    for f in args.rrd:
        if not f.exists():
            print(f"error: {f}: no such file", file=sys.stderr)
            return 2
    if not args.no_netns:  # again, inside a namespace with only the loopback interface up
        inner = [sys.executable, "-m", "tools.screenshot_view", *(argv if argv is not None else sys.argv[1:]),
                 "--no-netns"]
        cmd = "ip link set lo up && exec " + " ".join(quote_sh(a) for a in inner)
        return subprocess.run(["unshare", "--net", "sh", "-c", cmd]).returncode
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        print(f"error: --size {args.size!r}: not WIDTHxHEIGHT", file=sys.stderr)
        return 2
    missing = [b for b in (args.chromium, "rerun") if shutil.which(b) is None and not Path(b).exists()]
    if missing:
        print(f"error: not found: {', '.join(missing)} (chromium: apt-get install chromium; rerun: the rerun-sdk "
              "extra)", file=sys.stderr)
        return 2
    files = [f.resolve() for f in args.rrd]
    with tempfile.TemporaryDirectory(prefix="screenshot-split-") as tmp:
        if args.last > 1:
            files = [last_part(files[0], args.last, Path(tmp)), *files[1:]]
        if args.map_size > 0:
            from stages.record.rerun_sink import central_bounds, layout

            rbl = Path(tmp) / "layout.rbl"
            layout(central_bounds(args.map_size)).save("rtnav", rbl)
            files = [rbl, *files]
        screenshot(files, args.out, args.wait, width, height, args.chromium, args.every)
    if not args.full:
        shrink(args.out)
    print(f"{args.out}: {args.out.stat().st_size / 1e3:.0f} KB")
    return 0


def quote_sh(s: str) -> str:
    import shlex

    return shlex.quote(s)


if __name__ == "__main__":
    sys.exit(main())
