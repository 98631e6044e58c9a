"""The robot bridge: a ROS 2 robot in place of the simulator, for the agent's stages.

Subscribes to the robot's RGB (`sensor_msgs/Image` rgb8/bgr8, or `CompressedImage`), aligned depth
(16UC1 mm or 32FC1 m), `CameraInfo` and `nav_msgs/Odometry`; pairs them by stamp
(`stages.ros2.sync`) and writes the pipeline's `obs` and `state` in the simulator's message shapes.
Sends each new `cmd` as a `geometry_msgs/Twist` (clamped to the robot's limits; a zero Twist once
when the commands stop for `cmd_timeout_s`); a STOP is a zero Twist, the reason on `/rtnav/stop`,
and the end of the search (and of the run, with `stop_ends_run`). Publishes the map as a
`nav_msgs/OccupancyGrid` (transient local), the goal as a `PoseStamped`, the path as a `nav_msgs/Path`.

The target arrives as a param or on `/rtnav/target` (`std_msgs/String`, transient local); each
message there starts a new search (a new episode `index`). Until a target is known, and while the
odometry is silent, no state goes out, so nothing moves the robot. rclpy spins in its own thread
(`stages.ros2.node`): the callbacks convert and pair, the step takes what is ready and never waits.
Refused input (a wrong encoding or size, no CameraInfo yet, an old or out-of-order stamp) is one
log line for each of the first few of a kind, then counted (`ros2_dropped_<kind>` in the results).
"""

from __future__ import annotations

import math
import threading
import time
from typing import Literal

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from pydantic import BaseModel, ConfigDict, Field
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String

from pipeline.stage import Column, Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.common.robot import RobotLimits
from stages.ros2 import convert as cv
from stages.ros2.drops import Drops
from stages.ros2.node import QosConfig, RosNode, qos
from stages.ros2.ratecap import RateCap
from stages.ros2.sync import FrameSync

RESULTS_EVERY_S = 1.0
COLUMNS = [Column("ros2_obs", "obs out", "d"), Column("ros2_states", "states out", "d"),
           Column("ros2_twists", "twists", "d"), Column("ros2_superseded", "superseded", "d"),
           Column("ros2_dropped", "dropped", "d")]
_LIM = RobotLimits()


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RobotTopics(_Model):
    rgb: str = "/camera/color/image_raw"  # with rgb_transport compressed: this name + "/compressed"
    depth: str = "/camera/aligned_depth_to_color/image_raw"
    camera_info: str = "/camera/color/camera_info"
    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    map: str = "/rtnav/map"
    goal: str = "/rtnav/goal"
    path: str = "/rtnav/path"
    target: str = "/rtnav/target"
    stop: str = "/rtnav/stop"


class CameraMount(_Model):
    height: float = Field(default=0.88, gt=0)  # the optical centre above the floor, m
    pitch_deg: float = Field(default=0.0, ge=-90, le=90)  # positive looks up
    min_depth: float = Field(default=0.5, ge=0)  # depth outside this range is not used
    max_depth: float = Field(default=5.0, gt=0)


class Limits(_Model):
    v_max: float = Field(default=_LIM.v_max, gt=0)  # m/s
    w_max: float = Field(default=_LIM.w_max, gt=0)  # rad/s
    radius: float = Field(default=_LIM.radius, gt=0)  # m


class RobotBridgeParams(StageParams):
    width: int = Field(default=640, ge=8)  # the images' size: another size is refused, not resized
    height: int = Field(default=480, ge=8)
    topics: RobotTopics = RobotTopics()
    rgb_transport: Literal["raw", "compressed"] = "raw"
    qos: QosConfig = QosConfig()
    frame_id: str = "odom"  # the frame of the map, goal and path (the odometry's)
    camera: CameraMount = CameraMount()
    limits: Limits = Limits()
    target: str = ""  # the object to find; "" waits for one on topics.target
    stop_ends_run: bool = True  # a STOP ends the run; else the bridge waits for the next target
    state_hz: float = Field(default=30.0, gt=0)  # states a second (with fixed_rate exactly; else at most)
    # states on a fixed schedule of state_hz: a new odometry as soon as its slot has come, and where a
    # slot passes by half a period with none (odometry slower than state_hz, or late), the newest pose
    # again; so nav (run on each state) keeps state_hz whatever the odometry's timing, as the paper's
    # robot runs its Twist loop at a fixed 30 Hz on the latest pose. False: one state per odometry.
    fixed_rate: bool = True
    cmd_timeout_s: float = Field(default=0.5, gt=0)  # no new command for this long: one zero Twist
    odom_timeout_s: float = Field(default=0.5, gt=0)  # odometry silent this long: no state goes out
    map_hz: float = Field(default=1.0, gt=0)  # the OccupancyGrid's rate at most
    slop_s: float = Field(default=0.02, ge=0)  # RGB and depth stamps this close make a frame
    odom_slop_s: float = Field(default=0.1, ge=0)  # a frame this far past the newest odometry waits for it
    max_age_s: float = Field(default=1.0, gt=0)  # a frame this much older than the odometry is stale
    scene: str = "robot"  # what the states name as their scene
    domain_id: int | None = Field(default=None, ge=0, le=232)  # None: ROS_DOMAIN_ID (else 0)
    executor: Literal["single", "events"] = "single"  # rclpy's SingleThreadedExecutor, or its EventsExecutor
    log_first: int = Field(default=3, ge=0)  # refused inputs logged of each kind; the rest counted


class RobotBridgeStage(Stage):
    """Writes `state` and `obs` from the robot; reads `cmd` (and the optional `map`, `goal`, `path`)."""

    Params = RobotBridgeParams
    wall_clock_only = "a robot and DDS run on the wall clock"
    reads = {"cmd": m.CMD, "map": m.MAP.optional(), "goal": m.GOAL.optional(), "path": m.PATH.optional()}
    writes = {"state": m.STATE, "obs": m.OBS}

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        return {"H": params.height, "W": params.width}

    def setup(self, ctx: StageContext) -> None:
        p: RobotBridgeParams = ctx.params
        self.p = p
        self.lock = threading.Lock()
        self.sync = FrameSync(p.slop_s, p.odom_slop_s, p.max_age_s)
        self.drops = Drops(ctx.log, p.log_first)
        self.camera: cv.CameraModel | None = None
        self.odom: cv.Odom | None = None
        self.odom_at = 0.0  # monotonic time of the newest odometry
        self.targets: list[str] = [p.target] if p.target else []  # arrived, not yet taken up
        self.received = {"rgb": 0, "depth": 0, "camera_info": 0, "odom": 0, "target": 0}
        self.odom_unsent = 0  # odometries of a search replaced by a newer one before a state carried them
        self.counts = {"obs": 0, "states": 0, "twists": 0, "stops": 0, "watchdog_stops": 0, "maps": 0, "goals": 0,
                       "paths": 0, "stale_cmds": 0, "cap_waits": 0, "state_repeats": 0}
        self.index, self.category, self.done = -1, "", False
        self.step_id, self.last_cmd_step, self.cmd_seq = 0, -1, 0
        self.t0: float | None = None  # the first odometry stamp: states' sim_time counts from it
        self.state_odom: float | None = None  # the stamp of the odometry the last state carried
        self.state_cap = RateCap(p.state_hz)  # a schedule: the step's 100 Hz grid keeps a 30 Hz odometry's rate
        self.cmd_at: float | None = None  # when the last non-zero Twist went out (None: the robot is stopped)
        self.map_at = -math.inf
        self.seen: dict[str, int] = {}
        self.silent_logged = False
        self.limits_meta = m.LimitsMeta(v_max=p.limits.v_max, w_max=p.limits.w_max, radius=p.limits.radius)
        self.pitch = math.radians(p.camera.pitch_deg)
        self.ros = RosNode(f"rtnav_{ctx.name}", p.domain_id, p.executor)
        t, sensors = p.topics, qos(p.qos.sensors, p.qos.depth)
        if p.rgb_transport == "compressed":
            self.ros.subscribe(CompressedImage, t.rgb + "/compressed", self._on_compressed, sensors)
        else:
            self.ros.subscribe(Image, t.rgb, self._on_rgb, sensors)
        self.ros.subscribe(Image, t.depth, self._on_depth, sensors)
        self.ros.subscribe(CameraInfo, t.camera_info, self._on_info, sensors)
        self.ros.subscribe(Odometry, t.odom, self._on_odom, sensors)
        self.ros.subscribe(String, t.target, self._on_target, qos("latched"))
        self.pub_cmd = self.ros.publisher(cv.Twist, t.cmd_vel, qos(p.qos.commands, p.qos.depth))
        self.pub_stop = self.ros.publisher(String, t.stop, qos("reliable"))
        self.pub_map = self.ros.publisher(OccupancyGrid, t.map, qos("latched"))
        self.pub_goal = self.ros.publisher(PoseStamped, t.goal, qos("latched"))
        self.pub_path = self.ros.publisher(Path, t.path, qos("latched"))
        self.ros.start()
        self._results_at = 0.0
        if not p.target:
            ctx.log.info("waiting for a target on %s (std_msgs/String, transient local)", t.target)

    # ---- the rclpy thread ----------------------------------------------------------------------
    def _image(self, topic: str, stream: str, stamp: float, value: np.ndarray | cv.Bad) -> None:
        with self.lock:
            self.received[stream] += 1
            if isinstance(value, cv.Bad):
                self.drops.note(topic, value)
                return
            if self.camera is None:
                self.drops.note(topic, cv.Bad("camera_info", f"no valid CameraInfo on {self.p.topics.camera_info} "
                                                             "yet"))
                return
            bad = (self.sync.add_rgb if stream == "rgb" else self.sync.add_depth)(stamp, value)
            if bad is not None:
                self.drops.note(topic, bad)

    def _on_rgb(self, msg: Image) -> None:
        self._image(self.p.topics.rgb, "rgb", cv.stamp_s(msg.header.stamp),
                    cv.rgb_from_image(msg, self.p.width, self.p.height))

    def _on_compressed(self, msg: CompressedImage) -> None:
        self._image(self.p.topics.rgb + "/compressed", "rgb", cv.stamp_s(msg.header.stamp),
                    cv.rgb_from_compressed(msg, self.p.width, self.p.height))

    def _on_depth(self, msg: Image) -> None:
        self._image(self.p.topics.depth, "depth", cv.stamp_s(msg.header.stamp),
                    cv.depth_from_image(msg, self.p.width, self.p.height))

    def _on_info(self, msg: CameraInfo) -> None:
        cam = cv.camera_from_info(msg, self.p.width, self.p.height)
        with self.lock:
            self.received["camera_info"] += 1
            if isinstance(cam, cv.Bad):
                self.drops.note(self.p.topics.camera_info, cam)
                return
            if cam != self.camera:
                self.ctx.log.info("camera: %dx%d, hfov %.1f deg%s", cam.width, cam.height, cam.hfov_deg,
                                  f" (the pipeline assumes square pixels and a centred principal point: {cam.caveat})"
                                  if cam.caveat else "")
            self.camera = cam

    def _on_odom(self, msg: Odometry) -> None:
        odom = cv.pose_from_odometry(msg)
        with self.lock:
            self.received["odom"] += 1
            bad = odom if isinstance(odom, cv.Bad) else self.sync.add_odom(odom)
            if bad is not None:
                self.drops.note(self.p.topics.odom, bad)
                return
            if self.category and self.odom is not None and self.odom.stamp != self.state_odom:
                self.odom_unsent += 1
            self.odom, self.odom_at = odom, time.monotonic()

    def _on_target(self, msg: String) -> None:
        with self.lock:
            self.received["target"] += 1
            if msg.data.strip():
                self.targets.append(msg.data.strip())

    # ---- the stage's thread --------------------------------------------------------------------
    def step(self, inputs: Inputs) -> Outputs | None:
        if self.ros.error is not None:
            raise RuntimeError(f"the rclpy thread stopped: {self.ros.error!r}")
        now = time.monotonic()
        with self.lock:
            targets, self.targets = self.targets, []
            odom, odom_at = self.odom, self.odom_at
            frame, bads = self.sync.take()
            for bad in bads:
                self.drops.note(self.p.topics.rgb, bad)
            camera = self.camera
        if targets:
            self._new_target(targets[-1])
            frame = None  # taken before the new search began
        self._commands(inputs, now)
        self._agent_outputs(inputs, now)
        self._maybe_results(now)
        if not self.category or odom is None:
            return None
        if now - odom_at > self.p.odom_timeout_s:
            if not self.silent_logged:
                self.ctx.log.warning("no odometry on %s for %.2f s: no state goes out", self.p.topics.odom,
                                     now - odom_at)
                self.silent_logged = True
            return None
        self.silent_logged = False
        if self.t0 is None:
            self.t0 = odom.stamp
        out: Outputs = {}
        fresh = odom.stamp != self.state_odom
        repeat = not fresh and self.p.fixed_rate and self.state_cap.overdue(now, 0.5 * self.state_cap.period)
        if fresh and not self.state_cap.ready(now):
            self.counts["cap_waits"] += 1  # a new odometry waits for its slot
        elif fresh or repeat:
            self.counts["state_repeats"] += repeat
            self.step_id += 1
            self.state_odom = odom.stamp
            self.state_cap.take(now)
            out["state"] = Out({"pose": self._pose(odom)}, self._state_meta(odom.stamp), sim_time=odom.stamp,
                               frame_id=self.step_id)
            self.counts["states"] += 1
        if frame is not None and camera is not None and self.step_id > 0:
            cam = m.CameraMeta(hfov_deg=camera.hfov_deg, height=self.p.camera.height,
                               min_depth=self.p.camera.min_depth, max_depth=self.p.camera.max_depth)
            meta = m.ObsMeta(**self._state_meta(frame.stamp).__dict__, camera=cam)
            out["obs"] = Out({"rgb": frame.rgb, "depth": frame.depth, "pose": self._pose(frame.pose)}, meta,
                             sim_time=frame.stamp, frame_id=self.step_id)
            self.counts["obs"] += 1
        return out or None

    def _pose(self, o: cv.Odom) -> np.ndarray:
        return np.array([o.x, o.z, o.yaw, self.pitch])

    def _state_meta(self, stamp: float) -> m.StateMeta:
        return m.StateMeta(step=self.step_id, index=self.index, episode=f"{self.category}#{self.index}",
                           scene=self.p.scene, category=self.category,
                           sim_time=round(max(0.0, stamp - (self.t0 or stamp)), 4), done=self.done,
                           cmd_step=self.last_cmd_step, collided=False, acting=False, limits=self.limits_meta)

    def _new_target(self, target: str) -> None:
        self.index += 1
        self.category, self.done = target, False
        self.ctx.log.info("search %d: the target is %r", self.index, target)
        with self.lock:
            self.sync.clear()
        self._send(0.0, 0.0)

    def _send(self, v: float, w: float) -> None:
        self.pub_cmd.publish(cv.twist(v, w))
        self.counts["twists"] += 1

    def _commands(self, inputs: Inputs, now: float) -> None:
        msg = inputs.get("cmd")
        if isinstance(msg, Received) and msg.seq != self.cmd_seq:
            self.cmd_seq = msg.seq
            cmd: m.CmdMeta = msg.meta
            if cmd.index != self.index or cmd.step <= self.last_cmd_step or self.done:
                self.counts["stale_cmds"] += 1
            else:
                self.last_cmd_step = cmd.step
                self._apply(cmd, msg.arrays["cmd"], now)
        if self.cmd_at is not None and now - self.cmd_at > self.p.cmd_timeout_s:
            self.ctx.log.warning("no command for %.2f s: the robot is told to stop", self.p.cmd_timeout_s)
            self._send(0.0, 0.0)
            self.counts["watchdog_stops"] += 1
            self.cmd_at = None

    def _apply(self, cmd: m.CmdMeta, arr: np.ndarray, now: float) -> None:
        if cmd.action == "STOP":
            self._send(0.0, 0.0)
            self.cmd_at, self.done = None, True
            self.counts["stops"] += 1
            self.pub_stop.publish(String(data=cmd.reason or "stop"))
            self.ctx.log.info("search %d (%s): STOP (%s)", self.index, self.category, cmd.reason or "no reason")
            if self.p.stop_ends_run:
                self._write_results()
                self.ctx.finish(f"STOP: {cmd.reason or 'no reason'}")
            return
        if cmd.action is not None:  # a discrete action: a robot takes velocities (nav's `velocity` executor)
            if cmd.action != "IDLE":
                self.drops.note(self.p.topics.cmd_vel, cv.Bad("command", f"discrete action {cmd.action} is not "
                                                                         "sent: use nav's velocity executor"))
            self._send(0.0, 0.0)
            self.cmd_at = None
            return
        v, w = float(arr[0]), float(arr[1])
        if not (math.isfinite(v) and math.isfinite(w)):
            self.drops.note(self.p.topics.cmd_vel, cv.Bad("command", f"non-finite command ({v}, {w})"))
            return
        lim = self.p.limits
        v, w = min(max(v, 0.0), lim.v_max), min(max(w, -lim.w_max), lim.w_max)
        self._send(v, w)
        self.cmd_at = now if (v or w) else None

    def _agent_outputs(self, inputs: Inputs, now: float) -> None:
        """The map (at map_hz at most), the goal and the path, each when new."""
        stamp = self.ros.now()
        for port in ("map", "goal", "path"):
            msg = inputs.get(port)
            if not isinstance(msg, Received) or msg.seq == self.seen.get(port) or msg.meta.index != self.index:
                continue
            if port == "map" and now - self.map_at < 1.0 / self.p.map_hz:
                continue
            self.seen[port] = msg.seq
            if port == "map":
                self.map_at = now
                mm: m.MapMeta = msg.meta
                self.pub_map.publish(cv.occupancy_grid(np.asarray(msg.arrays["obstacles"]),
                                                       np.asarray(msg.arrays["explored"]), mm.origin_xz, mm.px_per_m,
                                                       stamp, self.p.frame_id))
                self.counts["maps"] += 1
            elif port == "goal":
                g: m.GoalMeta = msg.meta
                if g.kind == "point":
                    self.pub_goal.publish(cv.pose_stamped(g.x, g.z, 0.0, stamp, self.p.frame_id))
                    self.counts["goals"] += 1
            else:
                pm: m.PathMeta = msg.meta
                self.pub_path.publish(cv.path_msg(np.asarray(msg.arrays["points"])[: pm.n], stamp, self.p.frame_id))
                self.counts["paths"] += 1

    # ---- results -------------------------------------------------------------------------------
    def _maybe_results(self, now: float) -> None:
        if now - self._results_at >= RESULTS_EVERY_S:
            self._results_at = now
            self._write_results()

    def _write_results(self) -> None:
        with self.lock:
            dropped = dict(self.drops.counts)
            received = dict(self.received)
            superseded = self.sync.superseded
            odom_unsent = self.odom_unsent
        fields = {f"ros2_{k}": v for k, v in self.counts.items()}
        fields |= {f"ros2_received_{k}": v for k, v in received.items()}
        fields |= {f"ros2_dropped_{k}": v for k, v in sorted(dropped.items())}
        fields |= {"ros2_dropped": sum(dropped.values()), "ros2_superseded": superseded,
                   "ros2_odom_unsent": odom_unsent, "ros2_searches": self.index + 1, "ros2_target": self.category}
        warnings = []
        if received["rgb"] == 0 and received["depth"] == 0:
            warnings.append(f"no image arrived on {self.p.topics.rgb} or {self.p.topics.depth}")
        if sum(dropped.values()):
            warnings.append("refused from ROS: " + ", ".join(f"{n} {k}" for k, n in sorted(dropped.items())))
        self.ctx.write_results(fields, COLUMNS, warnings)

    def teardown(self) -> None:
        ros = getattr(self, "ros", None)
        if ros is None:
            return
        try:
            if ros.context.ok():
                self._send(0.0, 0.0)  # whatever ends the run, the robot is left standing
        finally:
            self._write_results()
            ros.close()
