"""The oracle stage: reads the sim's state and its privileged shortest path, writes commands.

Named an oracle everywhere: it knows the answer, so it is the benchmark's sanity check and upper
bound, never an agent to compare with.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
from stages.oracle.controller import OracleController
from stages.sim.kinematics import Pose


class OracleStage(Stage):
    def setup(self, ctx: StageContext) -> None:
        super().setup(ctx)
        self.controller: OracleController | None = None
        self.episode: int | None = None

    def step(self, inputs: Inputs) -> Outputs | None:
        state, path = inputs.get("state"), inputs.get("oracle_path")
        if state is None or path is None or state.meta.get("done"):
            return None
        ep = state.meta["index"]  # the run's episode index: unique even if two episode ids repeat
        if path.meta.get("index") != ep:
            return None  # the path of this episode has not arrived yet
        if ep != self.episode:
            pts = [tuple(p) for p in np.asarray(path.arrays["path"])[: path.meta["n"]]]
            self.controller = OracleController(pts, v_max=0.25, w_max=math.radians(30))
            self.episode = ep
        x, z, yaw, pitch = (float(v) for v in state.arrays["pose"])
        cmd = self.controller.command(Pose(x, z, yaw, pitch))
        meta = {"step": state.meta["step"], "index": ep}
        if cmd is None:
            return {"cmd": Out({"cmd": np.zeros(3)}, {**meta, "action": "STOP"})}
        return {"cmd": Out({"cmd": np.array([cmd.v, cmd.w, cmd.pitch_rate])}, meta)}
