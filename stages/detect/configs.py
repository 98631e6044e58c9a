"""The detector backends' configs, one class each, chosen by `name` under the detect stage's `backend`:
`backend: {name: centernet, runner: auto-512}` (`backend: semantic` is short for `{name: semantic}`).

Light on purpose (pydantic only): `pipeline check` validates a graph without loading torch or a
model; `check()` refuses missing weights, `build()` imports the backend and loads it. Each says
which label set it names (`vocabulary`: coco, categories or open), published in the detections
meta so that the planner need not be told it by hand.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    from stages.detect.base import Detector


class DetectorConfig(BaseModel):
    """Base of the backends' configs: each adds `name: Literal[...]` and its `threshold`."""

    model_config = ConfigDict(extra="forbid")

    vocabulary: ClassVar[str]  # coco: COCO-80's labels; categories: the simulator's; open: the queries
    reads_masks: ClassVar[bool] = False  # True: reads the simulator's instance and category masks

    def check(self) -> None:
        """Refuse at graph check what would fail at setup (a UserError saying what is missing)."""

    def build(self, threads: int = 1) -> Detector:  # pragma: no cover - abstract
        raise NotImplementedError


class CenterNetConfig(DetectorConfig):
    """COCO-80 CenterNet (stages.detect.centernet)."""

    name: Literal["centernet"] = "centernet"
    vocabulary: ClassVar[str] = "coco"
    threshold: float = Field(default=0.25, ge=0, le=1)
    # centernet.RUNNER_NAMES; 'auto-512': bf16 (at 512) where the CPU has native bf16, else fast (TF.js-exact);
    # 'auto-320': bf16-320 where the CPU has native bf16, else fast-320
    runner: Literal["reference", "fast", "bf16", "fast-384", "bf16-384", "fast-320", "bf16-320",
                    "auto-320", "auto-512"] = "reference"

    def check(self) -> None:
        from stages.detect.assets import centernet_model_json
        from stages.detect.centernet import resolve_runner

        centernet_model_json()
        resolve_runner(self.runner)  # a bf16 runner on a CPU without bf16 convolutions

    def build(self, threads: int = 1) -> Detector:
        from stages.detect.centernet import CenterNetDetector

        return CenterNetDetector(threshold=self.threshold, threads=threads, runner=self.runner)


class Owlv2Config(DetectorConfig):
    """Open-vocabulary OWLv2 from a local folder (stages.detect.owlv2)."""

    name: Literal["owlv2"] = "owlv2"
    vocabulary: ClassVar[str] = "open"
    threshold: float = Field(default=0.1, ge=0, le=1)
    model_dir: str | None = None  # a save_pretrained folder; None: $RTNAV_OWLV2_DIR

    def check(self) -> None:
        from stages.detect.owlv2 import model_dir

        model_dir(self.model_dir)

    def build(self, threads: int = 1) -> Detector:
        from stages.detect.owlv2 import Owlv2Detector

        return Owlv2Detector(self.model_dir, threshold=self.threshold)


class SemanticConfig(DetectorConfig):
    """The STAND-IN reading the simulator's masks through a noise model (stages.detect.semantic)."""

    name: Literal["semantic"] = "semantic"
    vocabulary: ClassVar[str] = "categories"
    reads_masks: ClassVar[bool] = True
    threshold: float = Field(default=0.0, ge=0, le=1)
    seed: int = 0
    min_pixels: int = Field(default=20, ge=1)
    p_max: float = Field(default=0.95, ge=0, le=1)
    area50: float = Field(default=200.0, gt=0)  # pixels at which detection odds halve
    d0: float = Field(default=2.5, ge=0)  # metres before distance starts to hurt
    d_scale: float = Field(default=3.0, gt=0)
    confusion: float = Field(default=0.05, ge=0, le=1)
    jitter: float = Field(default=0.05, ge=0)
    false_positives: float = Field(default=0.1, ge=0)

    def build(self, threads: int = 1) -> Detector:
        from stages.detect.semantic import SemanticDetector

        return SemanticDetector(self)
