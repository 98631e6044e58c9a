"""The oracle stage: reads the sim's state and its privileged shortest path, writes commands.

Named an oracle everywhere: it knows the answer, so it is the benchmark's sanity check and upper
bound, never an agent to compare with. Its speed limits are those the sim announces in `state`.
"""

from __future__ import annotations

import numpy as np

from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext
from stages.common import messages as m
from stages.common.robot import Pose
from stages.oracle.controller import OracleController


class OracleStage(Stage):
    reads = {"state": m.STATE, "oracle_path": m.ORACLE_PATH}
    writes = {"cmd": m.CMD}

    def setup(self, ctx: StageContext) -> None:
        self.controller: OracleController | None = None
        self.episode: int | None = None

    def step(self, inputs: Inputs) -> Outputs | None:
        state, path = inputs["state"], inputs["oracle_path"]
        if state is None or path is None or state.meta.done:
            return None
        s: m.StateMeta = state.meta
        if path.meta.index != s.index:
            return None  # the path of this episode has not arrived yet
        if s.index != self.episode:
            pts = [tuple(p) for p in np.asarray(path.arrays["path"])[: path.meta.n]]
            self.controller = OracleController(pts, v_max=s.limits.v_max, w_max=s.limits.w_max)
            self.episode = s.index
        x, z, yaw, pitch = (float(v) for v in state.arrays["pose"])
        cmd = self.controller.command(Pose(x, z, yaw, pitch))
        if cmd is None:
            return {"cmd": Out({"cmd": np.zeros(3)}, m.CmdMeta(step=s.step, index=s.index, action="STOP"))}
        return {"cmd": Out({"cmd": np.array([cmd.v, cmd.w, cmd.pitch_rate])}, m.CmdMeta(step=s.step, index=s.index))}
