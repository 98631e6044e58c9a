"""The oracle's controller: follow a known shortest path, turning in place then driving straight.

It is the benchmark's sanity check and upper bound, not an agent: it is handed the true geodesic
path by the simulator. Within the robot's limits it does what the turn-aware t* assumes, so its
SCT (turn aware) should be close to 1 in `sync` and only lose the command latency in `real`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from stages.common.robot import DT, Command, Pose, heading_to, wrap

ARRIVED_M = 0.005  # a waypoint is reached within this distance
ALIGNED_RAD = math.radians(0.25)


@dataclass
class OracleController:
    path: list[tuple[float, float]]  # world (x, z), start first, a goal view point last
    v_max: float
    w_max: float
    i: int = 1
    done: bool = field(default=False)

    def command(self, pose: Pose) -> Command | None:
        """The next velocity command, or None when at the goal (time to call Stop)."""
        while self.i < len(self.path):
            tx, tz = self.path[self.i]
            dist = math.hypot(tx - pose.x, tz - pose.z)
            if dist > ARRIVED_M:
                break
            self.i += 1
        if self.i >= len(self.path):
            self.done = True
            return None
        tx, tz = self.path[self.i]
        dx, dz = tx - pose.x, tz - pose.z
        dist = math.hypot(dx, dz)
        err = wrap(heading_to(dx, dz) - pose.yaw)
        if abs(err) > ALIGNED_RAD:
            w = math.copysign(min(self.w_max, abs(err) / DT), err)  # never overshoot within one step
            return Command(w=w)
        v = min(self.v_max, dist / DT)
        w = max(-self.w_max, min(self.w_max, err / DT))
        return Command(v=v, w=w)
