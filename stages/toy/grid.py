"""Grid and RowSums: stages whose ports carry shape symbols, for the layout derivation.

Grid writes an H x W grid, H and W set by its params (`Stage.dims`), with an optional `labels`
array (group `labels`); RowSums reads it and writes its row sums, whose H comes from the grid's
channel, and optionally the indices of its K largest cells (K set by nothing but the channel).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, Field

from pipeline.ports import Array, Port
from pipeline.stage import Inputs, Out, Outputs, Stage, StageContext, StageParams


class GridMeta(BaseModel):
    step: int = Field(ge=0, le=1_000_000)
    name: str = Field(default="", max_length=8)


class GridParams(StageParams):
    height: int = Field(default=4, ge=1)
    width: int = Field(default=6, ge=1)


class Grid(Stage):
    Params = GridParams
    writes = {"grid": Port(arrays={"cells": Array("uint8", ("H", "W")),
                                   "labels": Array("int32", ("H", "W"), optional="labels")}, meta=GridMeta)}

    @classmethod
    def dims(cls, params: BaseModel) -> dict[str, int]:
        return {"H": params.height, "W": params.width}

    def setup(self, ctx: StageContext) -> None:
        self.count = 0
        self.labels = ctx.carries("grid", "labels")

    def step(self, inputs: Inputs) -> Outputs:
        self.count += 1
        cells = np.full((self.ctx.dims["H"], self.ctx.dims["W"]), self.count % 256, np.uint8)
        arrays = {"cells": cells, **({"labels": cells.astype(np.int32)} if self.labels else {})}
        return {"grid": Out(arrays, GridMeta(step=self.count, name="grid"))}


class RowSumsParams(StageParams):
    labels: bool = False  # read the grid's labels too (the channel must then carry them)


class RowSums(Stage):
    Params = RowSumsParams
    reads = {"grid": Port(arrays={"cells": Array("uint8", ("H", "W")),
                                  "labels": Array("int32", ("H", "W"), optional="labels")})}
    writes = {"sums": Port(arrays={"sums": Array("int64", ("H",))}),
              "top": Port(arrays={"idx": Array("int64", ("K",))}).optional()}

    @classmethod
    def ports(cls, params: BaseModel) -> tuple[dict[str, Port], dict[str, Port]]:
        if params.labels:
            return {"grid": cls.reads["grid"].requiring("labels")}, cls.writes
        return cls.reads, cls.writes

    def step(self, inputs: Inputs) -> Outputs | None:
        grid = inputs["grid"]
        if grid is None:
            return None
        cells = grid.arrays["cells"]
        out = {"sums": Out({"sums": cells.sum(axis=1).astype(np.int64)})}
        if "top" in self.ctx.writes:
            k = self.ctx.dims["K"]
            out["top"] = Out({"idx": np.argsort(cells, axis=None)[::-1][:k].astype(np.int64)})
        return out
