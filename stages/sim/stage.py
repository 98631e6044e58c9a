"""The sim stage: the embedded ObjectNav benchmark as a pipeline stage.

`real`: every 30 Hz wall-clock tick integrates one step with the newest command (the previous one
stays active until a newer arrives; commands computed from an older state than the last applied
are dropped, by step id) and publishes the state; RGB-D is rendered and published at `camera_hz`.
`sync`: the world waits: a tick without a new command does nothing; a new command is applied for
one step (velocities) or to its end (a discrete action), then the state and a fresh frame go out.
`lockstep`: `real`'s rule on the run's virtual clock (`ctx.now_ns()`); the runtime runs the episodes
one at a time (`episode_count`, `start_episode`, `episode_running`), each from a fresh world.
An episode's index (its key in the records, `index` in the metas) is its position in the episode
file, so an episode run alone (`first=k, limit=1`) is the same episode as inside the full list.
Each finished episode is a record of the `episodes` table (joined with what the other stages know of
it into the run folder's `episodes.jsonl`), and the aggregate so far
(with the sim's own missed ticks) goes out through the results hook; after the last episode the
stage ends the run.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, Field

from pipeline.errors import UserError
from pipeline.stage import Column, Inputs, Out, Outputs, Received, Stage, StageContext, StageParams
from stages.common import messages as m
from stages.common.robot import RobotLimits
from stages.sim.actions import Action, Primitive
from stages.sim.episodes import Episode, read_episodes
from stages.sim.kinematics import DT, Command
from stages.sim.metrics import EpisodeMetrics, aggregate
from stages.sim.render import CameraConfig, ShadingConfig
from stages.sim.scenes import cached_scene, navgrid_of
from stages.sim.simulator import Simulator

MAX_CATCH_UP = 30  # steps a late tick may integrate to catch up with the wall clock (1 s)
BEHIND_WARN = 0.01  # a real run whose sim missed more of its ticks than this says so
COLUMNS = [Column("episodes", "episodes", "d"), Column("success_rate", "SR", ".3f"), Column("spl", "SPL", ".3f"),
           Column("dtg_m", "DTG m", ".2f"), Column("sct", "SCT", ".3f"),
           Column("sct_turn_aware", "SCT turn-aware", ".3f"),
           Column("sim_missed_ticks_fraction", "sim missed ticks", ".2%")]


class SimParams(StageParams):
    episodes: str = ""  # the episode file (`run --episodes FILE` sets it)
    limit: int | None = Field(default=None, ge=1)  # at most this many episodes (`run --limit N`)
    first: int = Field(default=0, ge=0)  # skip the episodes before this one (0-based, in file order)
    stride: int = Field(default=1, ge=1)  # then every stride-th episode (a spread over a split's scenes)
    width: int = Field(default=640, ge=8)
    height: int = Field(default=480, ge=8)
    hfov_deg: float = Field(default=79.0, gt=0, lt=180)
    camera_height: float = 0.88
    min_depth: float = 0.5
    max_depth: float = 5.0
    camera_hz: float = Field(default=10.0, gt=0, le=30)
    success_distance: float = Field(default=0.1, gt=0)
    max_episode_s: float = Field(default=500.0, gt=0)  # the budget in sim seconds (`real`: the wall clock's)
    max_actions: int = Field(default=500, ge=1)  # `sync`: the budget in discrete actions (velocity commands
    # are one 1/30 s step each: their budget is max_episode_s of sim time, in both modes)
    cmd_timeout_s: float | None = Field(default=None, gt=0)  # `real`: a velocity command older than this
    # is not applied (the robot stops), as a base controller's watchdog does
    agent: str = "unknown"  # recorded in the results
    # the renderer (stages.sim.render): flat is the original; lit bakes its lighting at setup
    shading: Literal["flat", "lit"] = "flat"
    exposure: float = Field(default=1.0, gt=0)  # lit: scales the baked light before tone mapping
    blur_sigma: float = Field(default=0.6, ge=0)  # lit: camera blur, pixels
    noise_std: float = Field(default=2.0, ge=0)  # lit: sensor noise, 8-bit levels


class SimStage(Stage):
    """Reads `cmd`; writes `state` (every tick), `obs` (RGB-D at camera_hz), `oracle_path` (privileged)."""

    Params = SimParams
    lockstep_latency_ms = 0.0  # the world's tick takes no virtual time
    reads = {"cmd": m.CMD}
    writes = {"state": m.STATE, "obs": m.OBS, "oracle_path": m.ORACLE_PATH.optional(), "truth": m.TRUTH.optional()}

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        return {"H": params.height, "W": params.width}

    def setup(self, ctx: StageContext) -> None:
        p = ctx.params
        if not p.episodes:
            raise UserError(f"stage {ctx.name}: no episodes (give `run --episodes FILE` or "
                            f"--set stages.{ctx.name}.params.episodes=FILE)")
        every = read_episodes(p.episodes)
        self.positions = list(range(len(every)))[p.first::p.stride][: p.limit]  # file positions: the indices
        self.episodes: list[Episode] = [every[i] for i in self.positions]
        if not self.episodes:
            raise UserError(f"{p.episodes}: no episodes")
        self.camera = CameraConfig(p.width, p.height, p.hfov_deg, p.camera_height, p.min_depth, p.max_depth)
        self.limits = RobotLimits()
        self.limits_meta = m.LimitsMeta(v_max=self.limits.v_max, w_max=self.limits.w_max, radius=self.limits.radius)
        self.camera_meta = m.CameraMeta(hfov_deg=p.hfov_deg, height=p.camera_height, min_depth=p.min_depth,
                                        max_depth=p.max_depth)
        self.path_points = ctx.dims.get("P", 0) if "oracle_path" in ctx.channels else 0
        self.sync = ctx.clock == "sync"
        self.masks = ctx.carries("obs", "instance")
        if ctx.rate_hz != 30:
            raise UserError(f"stage {ctx.name}: rate_hz must be 30 (the world steps at 1/30 s), got {ctx.rate_hz}")
        self.render_every = max(1, round(30.0 / p.camera_hz))
        self.results: list[EpisodeMetrics] = []
        self.pos = -1  # in the selected episodes
        self.index = -1  # the episode's position in the file
        self.step_id = 0
        self.last_cmd_step = -1
        self.command = Command()
        # One simulator per (scene, floor): an episode's floor is its start height (a storey of a house).
        self.sims: dict[tuple[str, float], Simulator] = {}
        for e in self.episodes:  # build every scene (mesh, grid, ray-casting scene) now, not on the clock
            key = self._key(e)
            if key not in self.sims:
                scene = dataclasses.replace(cached_scene(e.scene_id), floor_y=key[1])
                self.sims[key] = Simulator(scene, navgrid_of(scene, self.limits.radius), self.camera, self.limits,
                                           threads=ctx.threads, success_distance=p.success_distance,
                                           time_limit_s=p.max_episode_s,
                                           max_actions=p.max_actions if self.sync else None,
                                           action_time_counts=not self.sync,
                                           shading=ShadingConfig(p.shading, p.exposure, p.blur_sigma, p.noise_std))
            self.sims[key].check(e)  # refuse a bad episode now, not halfway through the run
        self.lockstep = ctx.lockstep
        self.between = False  # lockstep: the episode ended, the next not started yet
        if not self.lockstep:
            self._next_episode()
        ctx.write_progress(0, len(self.episodes), "episodes")  # the terminal's progress line

    @staticmethod
    def _key(e: Episode) -> tuple[str, float]:
        return e.scene_id, round(float(e.start_position[1]), 2)

    # ---- lockstep: the runtime starts each episode (pipeline.lockstep.EpisodeSource) -------------------
    def episode_count(self) -> int:
        return len(self.episodes)

    def start_episode(self, i: int) -> str:
        """The i-th selected episode from a fresh start (step ids from 0); returns its key for keyed draws."""
        self.pos = i - 1
        self.step_id, self.last_cmd_step = 0, -1
        self._next_episode()
        self.between = False
        return self.sim.episode.episode_id

    def episode_running(self) -> bool:
        return not self.between

    def _next_episode(self) -> None:
        self.pos += 1
        self.index = self.positions[self.pos]
        e = self.episodes[self.pos]
        self.sim = self.sims[self._key(e)]
        self.sim.reset(e)
        self.command = Command()
        self.primitive: Primitive | None = None
        self.wall0: int | None = None  # ns: the episode's clock starts at its first tick
        self.cmd_ns = 0  # when the held velocity command was written
        self.stale_cmd = False
        self.actions = 0
        self.by_velocity = False  # a velocity command came: `actions` is no measure of this agent's steps
        self.publish_path = True
        self.fresh = True  # a new episode's first state goes out without waiting for a command
        self.collided = False
        self.tick = 0

    def _end_episode(self) -> None:
        now = self.ctx.now_ns()
        completion = self.sim.sim_time if self.sync else (now - (self.wall0 or now)) / 1e9
        metrics = self.sim.score(completion)
        self.results.append(metrics)
        truth = self._truth()  # where the goals were: for calibrating a verifier on this run
        # actions: the discrete commands taken (None for an agent that drove by velocities: its STOP is one), for
        # the eval's per-action rates
        actions = None if self.by_velocity else self.actions
        self.ctx.write_record("episodes", self.index, {**metrics.to_json(), "actions": actions,
                                                        "goal_objects": truth.objects, "goal_radius_m": truth.radius_m})
        self._write_results()
        if self.pos + 1 >= len(self.episodes):
            self.ctx.finish(f"{len(self.results)} episodes done")
        elif self.lockstep:
            self.between = True
        else:
            self._next_episode()

    def _write_results(self) -> None:
        """The aggregate so far, with the sim's missed ticks (its world ran slower than 30 Hz by that much)."""
        loop = self.ctx.loop_stats()
        total = loop["steps"] + loop["missed_ticks"]
        behind = round(loop["missed_ticks"] / total, 5) if total and not self.sync else None
        warnings = []
        if behind is not None and behind > BEHIND_WARN:
            warnings.append(f"the simulator fell behind: it missed {behind:.1%} of its 30 Hz ticks, so the agent "
                            "was scored against a slower world than the benchmark's")
        figures = aggregate(self.results)
        self.ctx.write_results({"agent": self.ctx.params.agent, **figures,
                                "sim_missed_ticks_fraction": behind}, COLUMNS, warnings)
        self.ctx.write_progress(len(self.results), len(self.episodes), "episodes",
                                {"SR": f"{figures['success_rate']:.3f}"})

    def _take_command(self, msg: Received | None) -> bool:
        """Adopt the newest command if it is newer than the last applied; True if it was.

        Velocities are clamped to the robot's limits (t* assumes them); a non-finite command is
        ignored with a warning rather than trusted (a malformed meta never reaches here: the runner
        skips it).
        """
        if msg is None:
            return False
        cmd: m.CmdMeta = msg.meta
        if cmd.index != self.index or cmd.step <= self.last_cmd_step:
            return False  # stale: computed from an older state, or for another episode
        self.last_cmd_step = cmd.step
        self.cmd_ns = msg.write_ns
        if cmd.action is not None:
            self.actions += 1  # the `sync` budget counts discrete actions; velocities run on sim time
            self.new_action = True
            act = Action[cmd.action]
            self.command = Command()
            if act is Action.STOP:
                self.sim.stop(cmd.reason)
            self.primitive = None if act in (Action.STOP, Action.IDLE) else Primitive(act, self.sim.pose)
            self._moved = 0.0
            return True
        v, w, pr = (float(x) for x in msg.arrays["cmd"])
        if not all(np.isfinite((v, w, pr))):
            self.ctx.log.warning("ignoring a non-finite command %r", (v, w, pr))
            return False
        lim = self.limits
        self.primitive = None
        self.by_velocity = True
        self.command = Command(min(max(v, 0.0), lim.v_max), min(max(w, -lim.w_max), lim.w_max),
                               min(max(pr, -lim.w_max), lim.w_max))
        return True

    def _advance(self) -> None:
        """One 1/30 s step: the held primitive's next command, or the held velocity command (unless
        the command watchdog finds it too old: then the robot stands still)."""
        cmd = self.command
        in_action = self.primitive is not None  # (its closing idle step included)
        timeout = self.ctx.params.cmd_timeout_s
        if timeout is not None and not self.sync and self.primitive is None:
            stale = self.ctx.now_ns() - self.cmd_ns > timeout * 1e9
            if stale and not self.stale_cmd:
                self.ctx.log.warning("episode %s: no command for %.2f s: the robot stops", self.sim.episode.episode_id,
                                     timeout)
            self.stale_cmd = stale
            if stale:
                cmd = Command()
        if self.primitive is not None:
            nxt = self.primitive.command(self.sim.pose, self._moved)
            if nxt is None:
                self.primitive = None
                cmd = Command()
            else:
                cmd = nxt
        before = self.sim.path_m
        self.collided = self.sim.apply(cmd, in_action=in_action)
        self._moved = self.sim.path_m - before

    def step(self, inputs: Inputs) -> Outputs | None:
        self.new_action = False
        new = self._take_command(inputs["cmd"])
        if self.sync:
            if not new and not self.fresh:
                return None  # the world waits for the agent
            self.fresh = False
            if new and not self.sim.done:  # (a fresh episode publishes its start state without moving)
                if self.primitive is not None:
                    while self.primitive is not None and not self.sim.done:
                        self._advance()  # a discrete action runs to its end: the world waited
                else:
                    self._advance()
                if self.new_action:
                    self.sim.count_action()  # the max_actions-th ends the episode: the last one applied
            render = True
        else:
            now = self.ctx.now_ns()
            if self.wall0 is None:
                self.wall0 = now
            # Real time: the world is where the run's clock says, even after missed ticks.
            due = max(1, int((now - self.wall0) / 1e9 / DT) + 1 - self.sim.steps)
            for _ in range(min(due, MAX_CATCH_UP)):
                if self.sim.done:
                    break
                self._advance()
            render = self.tick % self.render_every == 0
        self.tick += 1
        self.step_id += 1
        out = self._outputs(render)
        if self.sim.done:
            self._end_episode()
        return out

    def _truth(self) -> m.TruthMeta:
        """Privileged: where the goal objects are, for the `oracle` VLM stand-in."""
        e = self.sim.episode
        by_id = {o.object_id: o for o in self.sim.scene.objects}
        radius = max((math.hypot(by_id[g.object_id].size[0], by_id[g.object_id].size[2]) / 2
                      for g in e.goals if g.object_id in by_id), default=0.5)
        return m.TruthMeta(index=self.index, episode=e.episode_id, category=e.object_category,
                           objects=[(g.position[0], g.position[2]) for g in e.goals], radius_m=round(radius + 0.3, 3))

    def _outputs(self, render: bool) -> Outputs:
        s, e = self.sim, self.sim.episode
        state = m.StateMeta(step=self.step_id, index=self.index, episode=e.episode_id, scene=e.scene_id,
                            category=e.object_category, sim_time=round(s.sim_time, 4), done=s.done,
                            cmd_step=self.last_cmd_step, collided=self.collided, acting=self.primitive is not None,
                            limits=self.limits_meta)
        pose = np.array([s.pose.x, s.pose.z, s.pose.yaw, s.pose.pitch])
        out: Outputs = {}
        if self.publish_path and self.path_points:  # first: a reader woken by the state must find this
            path = np.zeros((self.path_points, 2))  # episode's path
            pts = list(s.shortest) or [(s.pose.x, s.pose.z)]
            if len(pts) > self.path_points:  # thinning a taut path would cut its corners: refuse instead
                raise UserError(f"episode {e.episode_id}: its shortest path has {len(pts)} corners, more than "
                                f"the {self.path_points} the oracle_path channel holds")
            path[: len(pts)] = np.asarray(pts)
            out["oracle_path"] = Out({"path": path}, m.OraclePathMeta(index=self.index, episode=e.episode_id,
                                                                      n=len(pts)))
        if self.publish_path and "truth" in self.ctx.channels:
            out["truth"] = Out({}, self._truth())
        self.publish_path = False
        out["state"] = Out({"pose": pose}, state, sim_time=s.sim_time, frame_id=self.step_id)
        if render:
            frame = s.render(masks=self.masks)
            arrays = {"rgb": frame.rgb, "depth": frame.depth, "pose": pose}
            if self.masks:
                arrays |= {"instance": frame.instance, "category": frame.category}
            # the camera is what a perception stage needs to back-project this frame
            camera = self.camera_meta.model_copy(update={"floor_y": float(s.scene.floor_y)})
            obs = m.ObsMeta(**state.__dict__, camera=camera)
            out["obs"] = Out(arrays, obs, sim_time=s.sim_time, frame_id=self.step_id)
        return out
