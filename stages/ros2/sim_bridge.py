"""The embedded simulator as a ROS 2 robot: its camera and odometry out on the robot's topics, `cmd_vel` in.

Triggered by the sim's `state` (30 Hz): each new state goes out as `nav_msgs/Odometry`, each new
`obs` as an RGB `Image` (rgb8), an aligned depth `Image` (16UC1 mm, as a RealSense sends it, or
32FC1 m) and a `CameraInfo`, all with the stamp of the odometry of the frame's own step, so a
frame pairs with its pose exactly. A new episode publishes its target on `/rtnav/target` (transient local). The
newest `Twist` on `cmd_vel` becomes the sim's `cmd` (velocities); a message on `/rtnav/stop` becomes
a STOP with its text as the reason (one that arrives within `stop_guard_s` of a new target is taken
for the previous episode's and dropped). So the agent's graph drives the sim through DDS alone
(`profiles/rtnav-ros2.yaml`); only the privileged channels (`truth`) still go by shared memory.
"""

from __future__ import annotations

import threading
import time
from typing import Literal

import numpy as np
from nav_msgs.msg import Odometry
from pydantic import Field
from sensor_msgs.msg import CameraInfo, Image
from std_msgs.msg import String

from pipeline.stage import Column, Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.ros2 import convert as cv
from stages.ros2.drops import Drops
from stages.ros2.node import QosConfig, RosNode, qos
from stages.ros2.stage import RobotTopics

COLUMNS = [Column("sim_ros2_frames", "frames out", "d"), Column("sim_ros2_odom", "odom out", "d"),
           Column("sim_ros2_twists", "twists in", "d"), Column("sim_ros2_stops", "stops in", "d")]


class SimBridgeParams(StageParams):
    topics: RobotTopics = RobotTopics()
    qos: QosConfig = QosConfig()
    depth_encoding: Literal["16UC1", "32FC1"] = "16UC1"
    odom_frame: str = "odom"
    base_frame: str = "base_link"
    camera_frame: str = "camera_color_optical_frame"
    stop_guard_s: float = Field(default=0.5, ge=0)
    domain_id: int | None = Field(default=None, ge=0, le=232)
    executor: Literal["single", "events"] = "single"
    log_first: int = Field(default=3, ge=0)


class SimBridgeStage(Stage):
    """Reads the sim's `state` and `obs`; writes its `cmd` from what arrives on `cmd_vel` and `/rtnav/stop`."""

    Params = SimBridgeParams
    wall_clock_only = "DDS delivers messages on the wall clock"
    reads = {"state": m.STATE, "obs": m.OBS}
    writes = {"cmd": m.CMD}

    def setup(self, ctx: StageContext) -> None:
        p: SimBridgeParams = ctx.params
        self.p = p
        self.lock = threading.Lock()
        self.drops = Drops(ctx.log, p.log_first)
        self.twist: tuple[float, float] | None = None  # the newest, not yet handed to the sim
        self.stops: list[tuple[float, str]] = []  # (monotonic arrival, reason)
        self.counts = {"frames": 0, "odom": 0, "twists": 0, "stops": 0, "stale_stops": 0, "targets": 0}
        self.index, self.target_at = -1, -np.inf
        self.state_seq = self.obs_seq = 0
        self.cmd_step = -1
        self.stamps: dict[int, float] = {}  # the odometry stamp of each recent state step
        self.ros = RosNode(f"rtnav_{ctx.name}", p.domain_id, p.executor)
        t, sensors = p.topics, qos(p.qos.sensors, p.qos.depth)
        self.pub_rgb = self.ros.publisher(Image, t.rgb, sensors)
        self.pub_depth = self.ros.publisher(Image, t.depth, sensors)
        self.pub_info = self.ros.publisher(CameraInfo, t.camera_info, sensors)
        self.pub_odom = self.ros.publisher(Odometry, t.odom, sensors)
        self.pub_target = self.ros.publisher(String, t.target, qos("latched"))
        self.ros.subscribe(cv.Twist, t.cmd_vel, self._on_twist, qos(p.qos.commands, p.qos.depth))
        self.ros.subscribe(String, t.stop, self._on_stop, qos("reliable"))
        self.ros.start()
        self._results_at = 0.0

    def _on_twist(self, msg: cv.Twist) -> None:
        vw = cv.velocity_from_twist(msg)
        with self.lock:
            if isinstance(vw, cv.Bad):
                self.drops.note(self.p.topics.cmd_vel, vw)
                return
            self.twist = vw
            self.counts["twists"] += 1

    def _on_stop(self, msg: String) -> None:
        with self.lock:
            self.stops.append((time.monotonic(), msg.data))

    def step(self, inputs: Inputs) -> Outputs | None:
        if self.ros.error is not None:
            raise RuntimeError(f"the rclpy thread stopped: {self.ros.error!r}")
        state, obs = inputs["state"], inputs["obs"]
        if not isinstance(state, Received):
            return None
        s: m.StateMeta = state.meta
        stamp = self.ros.now()
        if s.index != self.index:
            self.index, self.target_at = s.index, time.monotonic()
            self.pub_target.publish(String(data=s.category))
            self.counts["targets"] += 1
        if state.seq != self.state_seq:
            self.state_seq = state.seq
            x, z, yaw, _ = (float(v) for v in state.arrays["pose"])
            self.pub_odom.publish(cv.odometry_of(x, z, yaw, stamp, self.p.odom_frame, self.p.base_frame))
            self.counts["odom"] += 1
            self.stamps[s.step] = stamp
            while len(self.stamps) > 8:
                self.stamps.pop(next(iter(self.stamps)))
        if isinstance(obs, Received) and obs.seq != self.obs_seq and obs.meta.index == s.index:
            self.obs_seq = obs.seq
            # the stamp of the odometry of the frame's own step (the sim commits state before obs, so a
            # step woken by the state may find the previous step's frame)
            self._publish_frame(obs, self.stamps.get(obs.meta.step, stamp))
        out = self._command(s)
        now = time.monotonic()
        if now - self._results_at >= 1.0:
            self._results_at = now
            self._write_results()
        return out

    def _publish_frame(self, obs: Received, stamp: float) -> None:
        rgb, depth = np.asarray(obs.arrays["rgb"]), np.asarray(obs.arrays["depth"])
        f = self.p.camera_frame
        self.pub_rgb.publish(cv.image_of_rgb(rgb, stamp, f))
        self.pub_depth.publish(cv.image_of_depth(depth, stamp, f, self.p.depth_encoding))
        self.pub_info.publish(cv.camera_info_of(rgb.shape[1], rgb.shape[0], obs.meta.camera.hfov_deg, stamp, f))
        self.counts["frames"] += 1

    def _command(self, s: m.StateMeta) -> Outputs | None:
        with self.lock:
            twist, self.twist = self.twist, None
            stops, self.stops = self.stops, []
        self.cmd_step = max(s.step, self.cmd_step + 1)  # newer than any command the sim applied
        for at, reason in stops:
            if at - self.target_at < self.p.stop_guard_s:
                self.counts["stale_stops"] += 1
                self.ctx.log.warning("a STOP (%s) arrived %.2f s after episode %d's target: taken as the previous "
                                     "episode's, dropped", reason, at - self.target_at, s.index)
                continue
            self.counts["stops"] += 1
            return {"cmd": Out({"cmd": np.zeros(3)}, m.CmdMeta(step=self.cmd_step, index=s.index, action="STOP",
                                                               reason=reason))}
        if twist is None:
            return None
        return {"cmd": Out({"cmd": np.array([twist[0], twist[1], 0.0])}, m.CmdMeta(step=self.cmd_step, index=s.index))}

    def _write_results(self) -> None:
        with self.lock:
            fields = {f"sim_ros2_{k}": v for k, v in self.counts.items()}
            fields |= {f"sim_ros2_dropped_{k}": v for k, v in self.drops.counts.items()}
        self.ctx.write_results(fields, COLUMNS)

    def teardown(self) -> None:
        ros = getattr(self, "ros", None)
        if ros is not None:
            self._write_results()
            ros.close()
