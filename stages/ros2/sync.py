"""Pairing a robot's RGB, depth and odometry by stamp: the pure part of the bridge (no ROS, no threads).

An RGB image and a depth image whose stamps are within `slop_s` make a frame (a RealSense's aligned
depth carries its colour image's stamp); the frame's pose is the odometry interpolated at its stamp
(within `odom_slop_s` past the newest odometry it waits, further it is dropped as stale). Each
stream's stamps must increase: an image older than the last one of its stream, or than the last
frame taken, is refused. `take()` hands over the newest complete frame and forgets the older ones,
which were superseded (counted, not errors). The caller holds a lock around every call.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from stages.common.robot import wrap
from stages.ros2.convert import Bad, Odom


@dataclass(frozen=True)
class Frame:
    stamp: float  # the RGB image's, s
    rgb: np.ndarray
    depth: np.ndarray
    pose: Odom  # interpolated at `stamp`


class FrameSync:
    def __init__(self, slop_s: float = 0.02, odom_slop_s: float = 0.1, max_age_s: float = 1.0, keep: int = 8,
                 odom_keep: int = 200):
        self.slop_s, self.odom_slop_s, self.max_age_s = slop_s, odom_slop_s, max_age_s
        self.rgb: deque[tuple[float, np.ndarray]] = deque(maxlen=keep)
        self.depth: deque[tuple[float, np.ndarray]] = deque(maxlen=keep)
        self.odom: deque[Odom] = deque(maxlen=odom_keep)
        self.taken = -math.inf  # the stamp of the last frame handed over
        self.superseded = 0  # complete frames never taken (a newer one was), and unpaired images forgotten

    def _check(self, stream: str, stamp: float, last: float | None) -> Bad | None:
        if not math.isfinite(stamp) or stamp <= 0:
            return Bad("stamp", f"{stream} stamp {stamp!r} is not a time")
        if last is not None and stamp <= last:
            return Bad("stamp", f"{stream} stamp {stamp:.6f} is not after the previous one ({last:.6f}): out of order")
        if stamp <= self.taken:
            return Bad("stamp", f"{stream} stamp {stamp:.6f} is not after the last frame taken ({self.taken:.6f})")
        if self.odom and stamp < self.odom[-1].stamp - self.max_age_s:
            return Bad("stamp", f"{stream} stamp {stamp:.6f} is {self.odom[-1].stamp - stamp:.2f} s older than the "
                                f"odometry (more than {self.max_age_s:g} s)")
        return None

    def add_rgb(self, stamp: float, rgb: np.ndarray) -> Bad | None:
        bad = self._check("rgb", stamp, self.rgb[-1][0] if self.rgb else None)
        if bad is None:
            self._push(self.rgb, (stamp, rgb))
        return bad

    def add_depth(self, stamp: float, depth: np.ndarray) -> Bad | None:
        bad = self._check("depth", stamp, self.depth[-1][0] if self.depth else None)
        if bad is None:
            self._push(self.depth, (stamp, depth))
        return bad

    def _push(self, buf: deque, item: tuple[float, np.ndarray]) -> None:
        if len(buf) == buf.maxlen:
            self.superseded += 1
        buf.append(item)

    def add_odom(self, odom: Odom) -> Bad | None:
        if not math.isfinite(odom.stamp) or odom.stamp <= 0:
            return Bad("stamp", f"odom stamp {odom.stamp!r} is not a time")
        if self.odom and odom.stamp <= self.odom[-1].stamp:
            return Bad("stamp", f"odom stamp {odom.stamp:.6f} is not after the previous one "
                                f"({self.odom[-1].stamp:.6f}): out of order")
        self.odom.append(odom)
        return None

    def pose_at(self, stamp: float) -> Odom | Bad | None:
        """The odometry at `stamp` (interpolated); None: not yet known (the odometry is behind); Bad: never."""
        if not self.odom:
            return None
        last = self.odom[-1]
        if stamp > last.stamp:
            return last if stamp - last.stamp <= self.odom_slop_s else None
        first = self.odom[0]
        if stamp < first.stamp:
            return first if first.stamp - stamp <= self.odom_slop_s else \
                Bad("odom", f"no odometry near {stamp:.6f} (the oldest kept is {first.stamp:.6f})")
        stamps = [o.stamp for o in self.odom]
        i = bisect.bisect_left(stamps, stamp)
        b = self.odom[i]
        if b.stamp == stamp or i == 0:
            return b
        a = self.odom[i - 1]
        u = (stamp - a.stamp) / (b.stamp - a.stamp)
        return Odom(stamp, a.x + u * (b.x - a.x), a.z + u * (b.z - a.z), wrap(a.yaw + u * wrap(b.yaw - a.yaw)))

    def take(self) -> tuple[Frame | None, list[Bad]]:
        """The newest complete frame newer than the last taken (None if there is none yet), and the
        frames refused on the way (no odometry for them)."""
        bads: list[Bad] = []
        for i in range(len(self.rgb) - 1, -1, -1):
            stamp, rgb = self.rgb[i]
            match = min(((abs(ds - stamp), j) for j, (ds, _) in enumerate(self.depth)), default=None)
            if match is None or match[0] > self.slop_s:
                continue
            pose = self.pose_at(stamp)
            if pose is None:
                continue  # the odometry has not caught up yet: perhaps on a later call
            j = match[1]
            depth = self.depth[j][1]
            older_rgb, older_depth = i, j  # what is older than this frame goes, superseded or refused
            for _ in range(older_rgb + 1):
                self.rgb.popleft()
            for _ in range(older_depth + 1):
                self.depth.popleft()
            if isinstance(pose, Bad):
                bads.append(pose)
                return None, bads
            self.superseded += older_rgb
            self.taken = stamp
            return Frame(stamp, rgb, depth, pose), bads
        return None, bads

    def clear(self) -> None:
        """Forget the buffered images (a new episode: nothing seen before it belongs to it)."""
        self.superseded += len(self.rgb)
        self.rgb.clear()
        self.depth.clear()
