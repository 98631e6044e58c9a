"""The sim stage: the embedded ObjectNav benchmark as a pipeline stage.

`real`: every 30 Hz wall-clock tick integrates one step with the newest command (the previous one
stays active until a newer arrives; commands computed from an older state than the last applied
are dropped, by step id) and publishes the state; RGB-D is rendered and published at `camera_hz`.
`sync`: the world waits: a tick without a new command does nothing; a new command is applied for
one step (velocities) or to its end (a discrete action), then the state and a fresh frame go out.
Each finished episode is one line of `episodes.jsonl` in the run folder; after the last, the
aggregate goes to `metrics.json` and the stage ends the run.
"""

from __future__ import annotations

import dataclasses
import json
import time
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.errors import UserError
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
from shm import MessageSpec
from stages.sim.actions import Action, Primitive
from stages.sim.episodes import Episode, read_episodes
from stages.sim.kinematics import DT, Command
from stages.sim.metrics import EpisodeMetrics, aggregate
from stages.sim.render import CameraConfig, ShadingConfig
from stages.sim.scenes import cached_scene, navgrid_of
from stages.sim.simulator import RobotLimits, Simulator

PATH_POINTS = 256
MAX_CATCH_UP = 30  # steps a late tick may integrate to catch up with the wall clock (1 s)


class SimParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    episodes: str = ""  # overridden by `run --episodes`
    limit: int | None = Field(default=None, ge=1)
    width: int = Field(default=640, ge=8)
    height: int = Field(default=480, ge=8)
    hfov_deg: float = Field(default=79.0, gt=0, lt=180)
    camera_height: float = 0.88
    min_depth: float = 0.5
    max_depth: float = 5.0
    camera_hz: float = Field(default=10.0, gt=0, le=30)
    success_distance: float = Field(default=0.1, gt=0)
    agent: str = "unknown"  # recorded in metrics.json
    # the renderer (stages.sim.render): flat is the original; lit bakes its lighting at setup
    shading: Literal["flat", "lit"] = "flat"
    exposure: float = Field(default=1.0, gt=0)  # lit: scales the baked light before tone mapping
    blur_sigma: float = Field(default=0.6, ge=0)  # lit: camera blur, pixels
    noise_std: float = Field(default=2.0, ge=0)  # lit: sensor noise, 8-bit levels


class SimStage(Stage):
    """Reads `cmd`; writes `state` (every tick), `obs` (RGB-D at camera_hz), `oracle_path` (privileged)."""

    Params = SimParams

    @classmethod
    def check_channels(cls, reads: dict[str, MessageSpec], writes: dict[str, MessageSpec], params: BaseModel) -> None:
        missing = {"cmd"} - set(reads) | ({"state", "obs"} - set(writes))
        if missing:
            raise ValueError(f"SimStage needs channels {sorted(missing)} (reads cmd; writes state, obs)")
        if "oracle_path" in writes and [(a.name, a.shape) for a in writes["oracle_path"].arrays] != [
                ("path", (PATH_POINTS, 2))]:
            raise ValueError(f"channel 'oracle_path' must hold path: float64[{PATH_POINTS}, 2]")
        obs = {a.name: a for a in writes["obs"].arrays}
        p = params
        want = {"rgb": ("|u1", (p.height, p.width, 3)), "depth": ("<f4", (p.height, p.width))}
        for name in ("instance", "category"):  # optional: the answer key, for the `semantic` stand-in
            if name in obs:
                want[name] = ("<i4", (p.height, p.width))
        if ("instance" in obs) != ("category" in obs):
            raise ValueError("channel 'obs' must hold both instance and category masks, or neither")
        for name, (dtype, shape) in want.items():
            if name not in obs or (obs[name].dtype, obs[name].shape) != (dtype, shape):
                raise ValueError(f"channel 'obs' must hold {name}: {dtype}{list(shape)} for a {p.width}x{p.height} "
                                 "camera")

    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        p = ctx.params
        path = ctx.run_args.get("episodes") or p.episodes
        if not path:
            raise UserError("SimStage: no episodes (give `run --episodes FILE` or params.episodes)")
        self.episodes: list[Episode] = read_episodes(path)
        limit = ctx.run_args.get("limit") or p.limit
        if limit:
            self.episodes = self.episodes[:limit]
        if not self.episodes:
            raise UserError(f"{path}: no episodes")
        self.camera = CameraConfig(p.width, p.height, p.hfov_deg, p.camera_height, p.min_depth, p.max_depth)
        self.limits = RobotLimits(success_distance=p.success_distance)
        self.sync = ctx.clock == "sync"
        self.masks = any(a.name == "instance" for a in ctx.writes["obs"].arrays)
        if ctx.rate_hz != 30:
            raise UserError(f"stage {ctx.name}: rate_hz must be 30 (the world steps at 1/30 s), got {ctx.rate_hz}")
        self.render_every = max(1, round(30.0 / p.camera_hz))
        self.results: list[EpisodeMetrics] = []
        self.index = -1
        self.step_id = 0
        self.last_cmd_step = -1
        self.command = Command()
        # One simulator per (scene, floor): an episode's floor is its start height (a storey of a house).
        self.sims: dict[tuple[str, float], Simulator] = {}
        for e in self.episodes:  # build every scene (mesh, grid, ray-casting scene) now, not on the clock
            key = self._key(e)
            if key not in self.sims:
                scene = dataclasses.replace(cached_scene(e.scene_id), floor_y=key[1])
                self.sims[key] = Simulator(scene, navgrid_of(scene), self.camera, self.limits, threads=ctx.threads,
                                           shading=ShadingConfig(p.shading, p.exposure, p.blur_sigma, p.noise_std))
            self.sims[key].check(e)  # refuse a bad episode now, not halfway through the run
        self._next_episode()

    @staticmethod
    def _key(e: Episode) -> tuple[str, float]:
        return e.scene_id, round(float(e.start_position[1]), 2)

    def _next_episode(self) -> None:
        self.index += 1
        e = self.episodes[self.index]
        self.sim = self.sims[self._key(e)]
        self.sim.reset(e)
        self.command = Command()
        self.primitive: Primitive | None = None
        self.wall0: float | None = None  # the episode's clock starts at its first tick
        self.publish_path = True
        self.fresh = True  # a new episode's first state goes out without waiting for a command
        self.collided = False
        self.tick = 0

    def _end_episode(self) -> None:
        completion = self.sim.sim_time if self.sync else time.monotonic() - (self.wall0 or time.monotonic())
        m = self.sim.score(completion)
        self.results.append(m)
        run_dir = self.ctx.run_dir
        if run_dir is not None:
            with open(run_dir / "episodes.jsonl", "a") as f:
                f.write(json.dumps(m.to_json()) + "\n")
        if self.index + 1 >= len(self.episodes):
            if run_dir is not None:
                doc = {"agent": self.ctx.params.agent, "sim_stage": self.ctx.name, **aggregate(self.results)}
                tmp = run_dir / ".metrics.json.tmp"
                tmp.write_text(json.dumps(doc, indent=1))
                tmp.replace(run_dir / "metrics.json")
            self.ctx.finish(f"{len(self.results)} episodes done")
        else:
            self._next_episode()

    def _take_command(self, msg: Any) -> bool:
        """Adopt the newest command if it is newer than the last applied; True if it was.

        Velocities are clamped to the robot's limits (t* assumes them); a non-finite command or an
        unknown action is ignored with a warning rather than trusted.
        """
        if msg is None or not isinstance(msg.meta, dict):
            return False
        step = int(msg.meta.get("step", -1))
        if msg.meta.get("index") != self.index or step <= self.last_cmd_step:
            return False  # stale: computed from an older state, or for another episode
        self.last_cmd_step = step
        action = msg.meta.get("action")
        if action is not None:
            if action not in Action.__members__:
                self.ctx.log.warning("ignoring unknown action %r", action)
                return False
            act = Action[action]
            self.command = Command()
            if act is Action.STOP:
                self.sim.stop()
            self.primitive = None if act in (Action.STOP, Action.IDLE) else Primitive(act, self.sim.pose)
            self._moved = 0.0
            return True
        v, w, pr = (float(x) for x in msg.arrays["cmd"])
        if not all(np.isfinite((v, w, pr))):
            self.ctx.log.warning("ignoring a non-finite command %r", (v, w, pr))
            return False
        lim = self.limits
        self.primitive = None
        self.command = Command(min(max(v, 0.0), lim.v_max), min(max(w, -lim.w_max), lim.w_max),
                               min(max(pr, -lim.w_max), lim.w_max))
        return True

    def _advance(self) -> None:
        """One 1/30 s step: the held primitive's next command, or the held velocity command."""
        cmd = self.command
        if self.primitive is not None:
            nxt = self.primitive.command(self.sim.pose, self._moved)
            if nxt is None:
                self.primitive = None
                cmd = Command()
            else:
                cmd = nxt
        before = self.sim.path_m
        self.collided = self.sim.apply(cmd)
        self._moved = self.sim.path_m - before

    def step(self, inputs: Inputs) -> Outputs | None:
        new = self._take_command(inputs.get("cmd"))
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
            render = True
        else:
            now = time.monotonic()
            if self.wall0 is None:
                self.wall0 = now
            # Real time: the world is where the wall clock says, even after missed ticks.
            due = max(1, int((now - self.wall0) / DT) + 1 - self.sim.steps)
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

    def _outputs(self, render: bool) -> Outputs:
        s, e = self.sim, self.sim.episode
        meta = {"step": self.step_id, "index": self.index, "episode": e.episode_id, "scene": e.scene_id,
                "category": e.object_category, "sim_time": round(s.sim_time, 4), "done": s.done,
                "cmd_step": self.last_cmd_step, "collided": self.collided}
        pose = np.array([s.pose.x, s.pose.z, s.pose.yaw, s.pose.pitch])
        out: Outputs = {}
        if self.publish_path and "oracle_path" in self.ctx.writes:  # first: a reader woken by the state
            path = np.zeros((PATH_POINTS, 2))                       # must find this episode's path
            pts = list(s.shortest) or [(s.pose.x, s.pose.z)]
            if len(pts) > PATH_POINTS:  # thinning a taut path would cut its corners: refuse instead
                raise UserError(f"episode {e.episode_id}: its shortest path has {len(pts)} corners, more than "
                                f"the {PATH_POINTS} the oracle_path channel holds")
            path[: len(pts)] = np.asarray(pts)
            out["oracle_path"] = Out({"path": path}, {"index": self.index, "episode": e.episode_id, "n": len(pts)})
            self.publish_path = False
        out["state"] = Out({"pose": pose}, meta, sim_time=s.sim_time, frame_id=self.step_id)
        if render:
            masks = self.masks
            frame = s.render(masks=masks)
            arrays = {"rgb": frame.rgb, "depth": frame.depth, "pose": pose}
            if masks:
                arrays |= {"instance": frame.instance, "category": frame.category}
            cam = self.camera  # what a perception stage needs to back-project this frame
            camera = {"hfov_deg": cam.hfov_deg, "height": cam.camera_height, "min_depth": cam.min_depth,
                      "max_depth": cam.max_depth, "floor_y": float(s.scene.floor_y)}
            out["obs"] = Out(arrays, {**meta, "camera": camera}, sim_time=s.sim_time, frame_id=self.step_id)
        return out
