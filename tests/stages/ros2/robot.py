"""A "robot" for the bridge's tests, as its own process: an rclpy node that publishes RGB-D,
CameraInfo, odometry and targets by a script (good frames and every kind of bad one), and records
what comes back (cmd_vel, /rtnav/stop, the map, goal and path). Run inside a network namespace
(tests/stages/ros2/netns.py): python -m tests.stages.ros2.robot OUT.json"""

from __future__ import annotations

import json
import sys
import threading
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from stages.ros2 import convert as cv
from stages.ros2.node import qos

W, H, HFOV = 32, 24, 79.0
PERIOD = 0.05


def rgb_of(k: int) -> np.ndarray:
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 0], rgb[..., 1] = 10 + k, 200
    return rgb


def depth_of(k: int) -> np.ndarray:
    return np.full((H, W), 1.0 + 0.01 * k, np.float32)


def main(out_path: str) -> None:
    rclpy.init()
    node = rclpy.create_node("test_robot")
    sensors, latched = qos("reliable", 10), qos("latched")
    pub = {n: node.create_publisher(t, f"/camera/{topic}", sensors) for n, t, topic in
           [("rgb", Image, "color/image_raw"), ("depth", Image, "aligned_depth_to_color/image_raw"),
            ("info", CameraInfo, "color/camera_info")]}
    pub["odom"] = node.create_publisher(Odometry, "/odom", sensors)
    target = node.create_publisher(String, "/rtnav/target", latched)
    rec: dict = {"cmd_vel": [], "stop": [], "map": [], "goal": [], "path": [], "frames": []}
    lock = threading.Lock()

    def keep(name, fn):
        def cb(msg):
            with lock:
                rec[name].append(fn(msg))
        return cb

    node.create_subscription(Twist, "/cmd_vel", keep("cmd_vel", lambda m: (time.monotonic(), m.linear.x,
                                                                             m.angular.z)), qos("reliable"))
    node.create_subscription(String, "/rtnav/stop", keep("stop", lambda m: m.data), qos("reliable"))
    node.create_subscription(OccupancyGrid, "/rtnav/map", keep("map", lambda m: {
        "size": [m.info.width, m.info.height], "resolution": m.info.resolution, "frame": m.header.frame_id,
        "origin": [m.info.origin.position.x, m.info.origin.position.y],
        "occupied": np.flatnonzero(np.frombuffer(m.data, np.int8) == 100).tolist()}), latched)
    node.create_subscription(PoseStamped, "/rtnav/goal", keep("goal", lambda m: [m.pose.position.x,
                                                                                  m.pose.position.y]), latched)
    node.create_subscription(Path, "/rtnav/path", keep("path", lambda m: [[p.pose.position.x, p.pose.position.y]
                                                                          for p in m.poses]), latched)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    running = threading.Event()
    running.set()

    def spin_loop() -> None:
        while running.is_set():
            ex.spin_once(timeout_sec=0.05)

    spin = threading.Thread(target=spin_loop, daemon=True)
    spin.start()
    t_end = time.monotonic() + 15
    while time.monotonic() < t_end and not (all(p.get_subscription_count() for p in pub.values())
                                            and node.count_publishers("/cmd_vel")):
        time.sleep(0.01)  # the bridge's subscriptions matched: nothing published from here on is lost
    assert time.monotonic() < t_end, "the bridge never matched"
    t0 = time.time()

    def send(k: int, stamp: float, *, info: bool = True, rgb: np.ndarray | None = None, enc: str | None = None,
             depth_stamp: float | None = None, size: tuple[int, int] | None = None) -> None:
        x = 0.1 * k
        pub["odom"].publish(cv.odometry_of(-0.0, -x, 0.0, stamp, "odom", "base_link"))  # x_ros = x: ahead
        if info:
            pub["info"].publish(cv.camera_info_of(W, H, HFOV, stamp, "cam"))
        img = cv.image_of_rgb(rgb if rgb is not None else rgb_of(k), stamp, "cam")
        if size is not None:
            img = cv.image_of_rgb(np.zeros((size[1], size[0], 3), np.uint8), stamp, "cam")
        if enc == "bgr8":
            img = cv.image_of_rgb(rgb_of(k)[..., ::-1].copy(), stamp, "cam")
            img.encoding = "bgr8"
        elif enc is not None:
            img.encoding = enc
        pub["rgb"].publish(img)
        pub["depth"].publish(cv.image_of_depth(depth_of(k), stamp if depth_stamp is None else depth_stamp, "cam",
                                               "32FC1" if k % 2 else "16UC1"))

    target.publish(String(data="chair"))
    for k in range(2):  # before any CameraInfo: 2 RGB and 2 depth refused
        send(k, t0 + k * PERIOD, info=False)
        time.sleep(PERIOD)
    time.sleep(0.3)
    pub["info"].publish(cv.camera_info_of(W, H, HFOV, t0 + 0.1, "cam"))  # before the frames, whatever the order
    time.sleep(0.2)  # of delivery across topics
    for k in range(2, 12):
        stamp = t0 + k * PERIOD
        if k == 5:
            send(k, stamp, enc="mono8")  # wrong encoding: refused (its depth pairs with nothing)
        elif k == 6:
            send(k, stamp, size=(W // 2, H // 2))  # wrong size
        elif k == 7:
            send(k, stamp, enc="bgr8")
            bad = cv.camera_info_of(W * 2, H * 2, HFOV, stamp, "cam")
            pub["info"].publish(bad)  # a CameraInfo of another size: refused, the good one kept
            pub["depth"].publish(cv.image_of_depth(depth_of(k), t0 + 3 * PERIOD, "cam"))  # out of order
        elif k == 8:
            send(k, stamp)
            odom = cv.odometry_of(0.0, 0.0, 0.0, stamp + 0.01, "odom", "base_link")
            odom.pose.pose.orientation.w = 0.0
            pub["odom"].publish(odom)  # a zero quaternion: refused
        else:
            send(k, stamp)
        with lock:
            rec["frames"].append([k, stamp])
        time.sleep(PERIOD)
    time.sleep(1.0)
    target.publish(String(data="bed"))
    time.sleep(0.3)
    for k in range(12, 16):
        send(k, t0 + k * PERIOD + 0.3 + 1.0)
        time.sleep(PERIOD)
    time.sleep(1.0)
    with lock:
        doc = dict(rec)
    with open(out_path, "w") as f:
        json.dump(doc, f)
    running.clear()
    spin.join()
    ex.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main(sys.argv[1])
