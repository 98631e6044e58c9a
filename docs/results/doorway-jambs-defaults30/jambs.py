"""Where the three `target_stuck` failures of agent-rtnav-defaults30-veto stood, on the simulator's grid.

    PYTHONPATH=. python docs/results/doorway-jambs-defaults30/jambs.py > OUT   (OUT: output.txt beside it)

For each: the simulator's navigable grid (eroded by the robot's radius) round the pose nav's
records name for the give-ups (`@`; `#` forbidden to the robot's centre, one character per 5 cm
cell, every other row), then the escape alone (stages/nav/escape.py) started at poses within 2 cm
of it and 24 headings, fed the simulator's collisions and pushing straight on whenever it returns
nothing: how many of the tries get 0.3 m clear within 100 s, and how many of those needed an escape.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from stages.common.robot import Command, Pose, RobotLimits
from stages.nav.escape import Escape
from stages.sim.episodes import read_episodes
from stages.sim.kinematics import DT, step
from stages.sim.scenes import cached_scene, navgrid_of

STUCK = {"1-8": (2.24, 2.65), "2-4": (2.03, 6.1), "2-8": (5.91, 4.55)}  # decisions.jsonl, nav's poses
episodes = {e.episode_id: e for e in read_episodes("data/objectnav/val_mini/val_mini.json.gz")}
limits = RobotLimits()
for eid, (x, z) in STUCK.items():
    e = episodes[eid]
    grid = navgrid_of(dataclasses.replace(cached_scene(e.scene_id), floor_y=e.start_position[1]), limits.radius)
    r, c = grid.cell(x, z)
    print(f"{eid} ({e.scene_id}, {e.object_category}) at x {x}, z {z}: navigable {grid.navigable(x, z)}")
    k = 20
    for i in range(-k, k + 1, 2):
        print("  " + "".join("@" if (i, j) == (0, 0) else "." if grid.free[r + i, c + j] else "#"
                             for j in range(-k, k + 1)))
    starts = [(x + dx, z + dz) for dx in np.linspace(-0.02, 0.02, 9) for dz in np.linspace(-0.02, 0.02, 9)
              if grid.navigable(x + dx, z + dz)][:20]
    freed = escaped = 0
    for sx, sz in starts:
        for yaw_deg in range(0, 360, 15):
            pose, escape, collided = Pose(sx, sz, math.radians(yaw_deg), 0.0), Escape(), True
            for _ in range(3000):
                cmd = escape.update(pose, collided, limits.v_max, limits.w_max) or Command(limits.v_max, 0.0)
                pose, collided, _ = step(pose, cmd, grid, DT)
                if math.hypot(pose.x - sx, pose.z - sz) > 0.3:
                    freed += 1
                    escaped += escape.escapes > 0
                    break
    print(f"  0.3 m clear in {freed} of {len(starts) * 24} tries ({escaped} of them by an escape: "
          "the heading ran into the jamb)")
