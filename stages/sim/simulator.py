"""The simulator proper, without the runtime: an episode's world state, stepping, rendering, scoring.

`apply(cmd)` integrates one 1/30 s step with a velocity command and accounts path length,
collisions, sim time and idle / drive / turn time. The sim stage calls it once per due step, with
either the agent's velocity command or the next command of a held discrete-action primitive.

The budget (the seed paper's): `time_limit_s` of sim time (in `real`, the wall clock's), and in
`sync` `max_actions` discrete actions counted by `count_action()`. With `action_time_counts` off (the
sync stage's), the steps of a discrete action do not count towards the time limit: a 30 deg turn
takes 31 steps (1.03 s), so 500 actions would otherwise run out of 500 s before the 500th. At
the budget the episode ends with an implicit STOP (`metrics.score_episode`), end reason `timeout`.
"""

from __future__ import annotations

import numpy as np

from pipeline.errors import UserError
from stages.common.categories import CATEGORY_ID
from stages.common.navgrid import NavGrid
from stages.common.robot import RobotLimits
from stages.sim.assets.catalogue import categorise
from stages.sim.episodes import Episode
from stages.sim.kinematics import DT, Command, Pose, step
from stages.sim.metrics import EpisodeMetrics, score_episode, t_star_turn_aware
from stages.sim.render import FLAT, CameraConfig, Frame, Renderer, ShadingConfig
from stages.sim.scene import Scene

EPISODE_LIMIT_S = 500.0  # ObjectNav's budget in `real`: 500 s of sim time
DEFAULT_LIMITS = RobotLimits()


class Simulator:
    def __init__(self, scene: Scene, grid: NavGrid, camera: CameraConfig, limits: RobotLimits = DEFAULT_LIMITS,
                 threads: int = 0, success_distance: float = 0.1, time_limit_s: float = EPISODE_LIMIT_S,
                 shading: ShadingConfig = FLAT, max_actions: int | None = None, action_time_counts: bool = True):
        self.scene = scene
        self.grid = grid
        self.limits = limits
        self.success_distance = success_distance  # HM3D-v1's 0.1 m by default
        self.time_limit_s = time_limit_s
        self.max_actions = max_actions  # None: actions are not budgeted (`real`)
        self.action_time_counts = action_time_counts
        self.renderer = Renderer(scene, camera, threads, shading)
        self.episode: Episode | None = None

    def check(self, episode: Episode) -> list[tuple[float, float]]:
        """The goal view points; a start inside an obstacle or a goal absent from the scene is an error."""
        x, _, z = episode.start_position
        if not self.grid.navigable(x, z):
            raise UserError(f"episode {episode.episode_id}: start position ({x:.2f}, {z:.2f}) is inside an "
                            f"obstacle of scene {episode.scene_id}")
        targets = [(v.position[0], v.position[2]) for g in episode.goals for v in g.view_points]
        cat = episode.object_category
        ours = cat if cat in CATEGORY_ID else categorise(cat)  # HM3D's "sofa" is our couch
        if not targets or ours is None or not self.scene.objects_of(ours):
            raise UserError(f"episode {episode.episode_id}: goal category {cat!r} is absent "
                            f"from scene {episode.scene_id}")
        if not np.isfinite(self.grid.distance_at(self.grid.distance_field(targets), x, z)):
            raise UserError(f"episode {episode.episode_id}: no goal of {cat!r} is reachable from its start in "
                            f"scene {episode.scene_id}")
        return targets

    def reset(self, episode: Episode) -> Pose:
        """Start `episode` (see `check` for what is refused)."""
        targets = self.check(episode)
        x, _, z = episode.start_position
        self.episode = episode
        self.goal_field = self.grid.distance_field(targets)
        self.pose = Pose(x, z, episode.start_yaw, 0.0)
        self.d0 = self.grid.distance_at(self.goal_field, x, z)
        self.shortest = self.grid.shortest_polyline(self.goal_field, (x, z))
        self.t_star_turn = t_star_turn_aware(self.shortest, self.pose.yaw, self.limits.v_max, self.limits.w_max)
        self.sim_time = 0.0
        self.budget_s = 0.0  # the sim time that counts towards time_limit_s
        self.actions = 0
        self.path_m = 0.0
        self.collisions = 0
        self.steps = 0
        self.idle_s = self.drive_s = self.turn_s = 0.0
        self.stationary_s = 0.0  # the seed paper's idle: the pose did not change (pushing a wall counts)
        self.called_stop = False
        self.timed_out = False
        self.end_reason = ""
        return self.pose

    @property
    def done(self) -> bool:
        if not self.called_stop and not self.timed_out and self.budget_s >= self.time_limit_s:
            self.timed_out, self.end_reason = True, "timeout"
        return self.called_stop or self.timed_out

    def time_out(self) -> None:
        """The episode's budget ran out (the sim stage counts actions in `sync`)."""
        self.timed_out, self.end_reason = True, "timeout"

    def count_action(self) -> None:
        """One discrete action applied (after its last step): the `max_actions`-th ends the episode."""
        self.actions += 1
        if self.max_actions is not None and self.actions >= self.max_actions and not self.done:
            self.time_out()

    def apply(self, cmd: Command, in_action: bool = False) -> bool:
        """One fixed step with `cmd` (`in_action`: a step of a discrete action's primitive); True if
        the motion was blocked (a collision)."""
        before = self.pose
        self.pose, collided, moved = step(self.pose, cmd, self.grid, DT)
        if moved < 1e-4 and self.pose.yaw == before.yaw and self.pose.pitch == before.pitch:
            self.stationary_s += DT  # (a blocked move that creeps under 0.1 mm is no motion)
        self.sim_time += DT
        if self.action_time_counts or not in_action:
            self.budget_s += DT
        if cmd.v > 0:
            self.drive_s += DT
        elif cmd.w or cmd.pitch_rate:
            self.turn_s += DT
        else:
            self.idle_s += DT
        self.path_m += moved
        self.collisions += int(collided)
        self.steps += 1
        return collided

    def stop(self, reason: str = "") -> None:
        self.called_stop = True
        self.end_reason = f"stop: {reason}" if reason else "stop"

    def dtg(self) -> float:
        return self.grid.distance_at(self.goal_field, self.pose.x, self.pose.z)

    def render(self, masks: bool = False) -> Frame:
        return self.renderer.render(self.pose, masks=masks)

    def score(self, completion_s: float) -> EpisodeMetrics:
        assert self.episode is not None
        e = self.episode
        dtg = self.dtg()
        return score_episode(episode_id=e.episode_id, scene_id=e.scene_id, object_category=e.object_category,
                             called_stop=self.called_stop, dtg_m=dtg if np.isfinite(dtg) else 1e9,
                             success_distance=self.success_distance, d0=self.d0, path_m=self.path_m,
                             completion_s=completion_s, collisions=self.collisions,
                             t_star_turn_aware_s=self.t_star_turn, idle_s=round(self.idle_s, 3),
                             drive_s=round(self.drive_s, 3), turn_s=round(self.turn_s, 3),
                             stationary_s=round(self.stationary_s, 3),
                             end_reason=self.end_reason or ("timeout" if self.timed_out else ""),
                             timed_out=self.timed_out and not self.called_stop)
