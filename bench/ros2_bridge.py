"""The ROS 2 bridge's latency: a 640x480 RGB-D pair from an rclpy publisher in another process to the
pipeline's `obs` channel, beside a bare rclpy subscriber receiving the same messages in the same run.

Three processes in one network namespace with only loopback (the bench re-runs itself under
`unshare --net` unless --no-netns), ROS discovery on this host only: the publisher (rgb8 + 16UC1
aligned depth + CameraInfo + Odometry, the RealSense's shapes, at --hz), the bare subscriber
(rclpy's SingleThreadedExecutor, RGB and depth, recording when both of a pair are in), and the
pipeline under its supervisor: the bridge (`stages.ros2.stage`, its timer at --rate) and a probe
stage triggered by `obs`. A pair's latency is the monotonic time from just before the publisher
sends its RGB to the later of the pair's arrivals (bare) or to the `obs` message's commit (bridge).
    python -m bench.ros2_bridge [--frames 150] [--hz 15] [--rate 100] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pipeline.stage import Inputs, Outputs, Stage, StageContext
from stages.common import messages as m

W, H = 640, 480
QOS = "reliable"  # as a RealSense publishes: best effort loses most 1.5 MB pairs in Fast DDS's default setup
ROOT = Path(__file__).parents[1]


class ObsProbe(Stage):
    """Triggered by `obs`: keeps each message's stamp (its sim_time, the ROS stamp) and commit time."""

    reads = {"obs": m.OBS}
    writes = {"cmd": m.CMD}  # the bridge reads a `cmd` channel: this stage is its (silent) writer

    def setup(self, ctx: StageContext) -> None:
        self.seen: list[tuple[float, int]] = []

    def step(self, inputs: Inputs) -> Outputs | None:
        obs = inputs["obs"]
        if obs is not None:
            self.seen.append((obs.sim_time, obs.write_ns))
        return None

    def teardown(self) -> None:
        if self.ctx.run_dir is not None:
            (self.ctx.run_dir / "probe.json").write_text(json.dumps(self.seen))


def _wait_matched(pubs: list[Any], n: int, timeout: float) -> None:
    end = time.monotonic() + timeout
    while any(p.get_subscription_count() < n for p in pubs):
        if time.monotonic() > end:
            raise SystemExit(f"publisher: subscribers never matched ({[p.get_subscription_count() for p in pubs]})")
        time.sleep(0.01)


def publisher(out: str, frames: int, hz: float, subscribers: int) -> None:
    import rclpy
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import CameraInfo, Image

    from stages.ros2 import convert as cv
    from stages.ros2.node import qos

    rclpy.init()
    node = rclpy.create_node("bench_publisher")
    q = qos(QOS, 5)
    rgb_pub = node.create_publisher(Image, "/camera/color/image_raw", q)
    depth_pub = node.create_publisher(Image, "/camera/aligned_depth_to_color/image_raw", q)
    info_pub = node.create_publisher(CameraInfo, "/camera/color/camera_info", q)
    odom_pub = node.create_publisher(Odometry, "/odom", q)
    _wait_matched([rgb_pub, depth_pub], subscribers, 60)
    _wait_matched([info_pub, odom_pub], 1, 60)
    time.sleep(1.0)  # every reader's subscriptions are matched and running
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 255, (H, W, 3), np.uint8)
    depth = rng.uniform(0.3, 5.0, (H, W)).astype(np.float32)
    sent: dict[str, int] = {}
    t_next = time.monotonic()
    for k in range(frames):
        stamp = time.time()
        rgb_msg, depth_msg = cv.image_of_rgb(rgb, stamp, "cam"), cv.image_of_depth(depth, stamp, "cam")
        odom_pub.publish(cv.odometry_of(0.0, -0.01 * k, 0.0, stamp, "odom", "base_link"))
        info_pub.publish(cv.camera_info_of(W, H, 69.0, stamp, "cam"))
        sent[f"{cv.stamp_s(rgb_msg.header.stamp):.6f}"] = time.monotonic_ns()
        rgb_pub.publish(rgb_msg)
        depth_pub.publish(depth_msg)
        t_next += 1.0 / hz
        time.sleep(max(0.0, t_next - time.monotonic()))
    time.sleep(1.0)
    Path(out).write_text(json.dumps(sent))
    node.destroy_node()
    rclpy.try_shutdown()


def bare(out: str, seconds: float) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from stages.ros2.convert import stamp_s
    from stages.ros2.node import qos

    rclpy.init()
    node = rclpy.create_node("bench_bare")
    got: dict[str, list[int]] = {}

    def cb(msg: Image) -> None:
        now = time.monotonic_ns()
        got.setdefault(f"{stamp_s(msg.header.stamp):.6f}", []).append(now)

    node.create_subscription(Image, "/camera/color/image_raw", cb, qos(QOS, 5))
    node.create_subscription(Image, "/camera/aligned_depth_to_color/image_raw", cb, qos(QOS, 5))
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    end = time.monotonic() + seconds
    while time.monotonic() < end and not Path(out + ".stop").exists():
        ex.spin_once(timeout_sec=0.1)
    Path(out).write_text(json.dumps({k: max(v) for k, v in got.items() if len(v) == 2}))
    node.destroy_node()
    rclpy.try_shutdown()


def _graph(rate: float, executor: str) -> dict:
    return {"clock": "real",
            "channels": {"state": {"kind": "slot", "meta_max": 512}, "obs": {"kind": "slot", "meta_max": 1024},
                         "cmd": {"kind": "slot", "meta_max": 256}},
            "stages": {"robot": {"impl": "stages.ros2.stage:RobotBridgeStage", "rate_hz": rate, "budget_ms": 20,
                                 "threads": 1, "reads": ["cmd"], "writes": ["state", "obs"],
                                 "params": {"width": W, "height": H, "target": "chair", "executor": executor,
                                            "qos": {"sensors": QOS}}},
                       "probe": {"impl": "bench.ros2_bridge:ObsProbe", "trigger": "obs", "budget_ms": 20,
                                 "reads": ["obs"], "writes": ["cmd"]}}}


def _p(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def run(frames: int, hz: float, rate: float, executor: str) -> dict[str, Any]:
    tmp = Path(tempfile.mkdtemp(prefix="rtnav-bench-ros2-"))
    (tmp / "graph.yaml").write_text(yaml.safe_dump(_graph(rate, executor)))
    py = [sys.executable, "-m", "bench.ros2_bridge"]
    seconds = frames / hz + 40
    sup = subprocess.Popen([sys.executable, "-m", "pipeline", "run", str(tmp / "graph.yaml"), "--out", str(tmp / "run"),
                            "--duration", str(seconds), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    bare_p = subprocess.Popen([*py, "--role", "bare", "--out", str(tmp / "bare.json"), "--seconds", str(seconds)])
    pub_p = subprocess.Popen([*py, "--role", "publisher", "--out", str(tmp / "sent.json"), "--frames", str(frames),
                              "--hz", str(hz)])
    try:
        if pub_p.wait(timeout=seconds + 30) != 0:
            raise SystemExit("the publisher failed")
        (tmp / "bare.json.stop").touch()
        bare_p.wait(timeout=30)
        subprocess.run([sys.executable, "-m", "pipeline", "stop", str(tmp / "run")], capture_output=True, timeout=30)
        sup.wait(timeout=60)
    finally:
        for p in (sup, bare_p, pub_p):
            if p.poll() is None:
                p.kill()
    sent = json.loads((tmp / "sent.json").read_text())
    bare_at = json.loads((tmp / "bare.json").read_text())
    probe = {f"{t:.6f}": ns for t, ns in json.loads((tmp / "run" / "probe.json").read_text())}
    bare_ms = [(bare_at[k] - sent[k]) / 1e6 for k in sent if k in bare_at]
    bridge_ms = [(probe[k] - sent[k]) / 1e6 for k in sent if k in probe]
    # the bridge hands on the newest pair: one that a later pair overtook is superseded, never late;
    # so its survivors are also compared with the bare subscriber's times on those very pairs
    both = [k for k in sent if k in bare_at and k in probe]
    bare_both_ms = [(bare_at[k] - sent[k]) / 1e6 for k in both]
    bridge_both_ms = [(probe[k] - sent[k]) / 1e6 for k in both]
    summary = json.loads((tmp / "run" / "summary.json").read_text())
    prof = json.loads((tmp / "run" / "profile.json").read_text())
    robot = prof.get("stages", prof).get("robot", {})
    out = {"frames": frames, "hz": hz, "bridge_rate_hz": rate, "executor": executor,
           "transport": os.environ.get("FASTDDS_BUILTIN_TRANSPORTS", "DEFAULT"),
           "bare_received": len(bare_ms), "bridge_received": len(bridge_ms),
           "bare_p50_ms": _p(bare_ms, 50), "bare_p95_ms": _p(bare_ms, 95),
           "bridge_p50_ms": _p(bridge_ms, 50), "bridge_p95_ms": _p(bridge_ms, 95),
           "ratio_p50": _p(bridge_ms, 50) / _p(bare_ms, 50) if bare_ms else float("nan"),
           "both_received": len(both), "bare_both_p50_ms": _p(bare_both_ms, 50),
           "bridge_both_p50_ms": _p(bridge_both_ms, 50),
           "ratio_p50_same_pairs": _p(bridge_both_ms, 50) / _p(bare_both_ms, 50) if both else float("nan"),
           "bridge_dropped": summary.get("ros2_dropped"), "bridge_superseded": summary.get("ros2_superseded"),
           "bridge_step_p50_ms": robot.get("step_p50_ms"), "run_dir": str(tmp / "run")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", choices=["main", "publisher", "bare"], default="main")
    ap.add_argument("--out", default="")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--hz", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=100.0, help="the bridge stage's timer, Hz")
    ap.add_argument("--executor", choices=["single", "events"], default="single")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--no-netns", action="store_true", help="run here, not in a new network namespace")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.role == "publisher":
        return publisher(a.out, a.frames, a.hz, subscribers=2)
    if a.role == "bare":
        return bare(a.out, a.seconds)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("FASTDDS_BUILTIN_TRANSPORTS", "UDPv4")  # leaves no shared-memory files behind
    if not a.no_netns and os.environ.get("RTNAV_BENCH_NETNS") != "1":
        env = {**os.environ, "RTNAV_BENCH_NETNS": "1"}
        cmd = ["unshare", "--net", "sh", "-c", 'ip link set lo up && exec "$0" "$@"', sys.executable, "-m",
               "bench.ros2_bridge", *sys.argv[1:]]
        raise SystemExit(subprocess.run(cmd, env=env, cwd=ROOT).returncode)
    res = run(a.frames, a.hz, a.rate, a.executor)
    if a.json:
        print(json.dumps(res))
        return
    print(f"{W}x{H} RGB-D pairs at {a.hz:g} Hz, {a.frames} sent; transport {res['transport']}; bridge timer "
          f"{a.rate:g} Hz, executor {a.executor}")
    print(f"  bare rclpy subscriber: {res['bare_received']} pairs, p50 {res['bare_p50_ms']:.2f} ms, "
          f"p95 {res['bare_p95_ms']:.2f} ms")
    print(f"  bridge to obs:         {res['bridge_received']} pairs, p50 {res['bridge_p50_ms']:.2f} ms, "
          f"p95 {res['bridge_p95_ms']:.2f} ms")
    print(f"  the bridge superseded {res['bridge_superseded']} (a newer pair in before its step took it), "
          f"dropped {res['bridge_dropped']}")
    print(f"  ratio of the p50s: {res['ratio_p50']:.2f} (target <= 1.5)")
    print(f"  on the {res['both_received']} pairs both received: bare p50 {res['bare_both_p50_ms']:.2f} ms, "
          f"bridge p50 {res['bridge_both_p50_ms']:.2f} ms, ratio {res['ratio_p50_same_pairs']:.2f}")


if __name__ == "__main__":
    main()
