"""`owlv2`: open-vocabulary detection with OWLv2 through transformers, from a local folder.

No registry here carries OWLv2 weights, so the folder (a `save_pretrained` of the model, its image
processor and tokenizer) must be put in place by hand: the detect stage's `params.backend.model_dir`,
else $RTNAV_OWLV2_DIR.
Nothing is downloaded (HF_HUB_OFFLINE=1). The image processor is the PIL one: transformers' default
OWLv2 processor needs torchvision, which does not import beside the CPU torch build used here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pipeline.errors import UserError
from stages.detect.base import Detections, FrameInput

REQUIRED = ("config.json", "preprocessor_config.json")


def model_dir(given: str | Path | None = None) -> Path:
    """The folder to load from, or a UserError naming what is missing."""
    raw = given or os.environ.get("RTNAV_OWLV2_DIR")
    if not raw:
        raise UserError("detector 'owlv2': no weights folder (set the detect stage's params.backend.model_dir or "
                        "RTNAV_OWLV2_DIR to a save_pretrained folder of an OWLv2 model, processor and tokenizer)")
    path = Path(raw)
    missing = [n for n in REQUIRED if not (path / n).exists()]
    weights = list(path.glob("*.safetensors")) + list(path.glob("pytorch_model*.bin"))
    if missing or not weights:
        raise UserError(f"detector 'owlv2': {path} lacks {missing + ([] if weights else ['model weights'])}")
    return path


class Owlv2Detector:
    name = "owlv2"

    def __init__(self, folder: str | Path | None = None, threshold: float = 0.1) -> None:
        os.environ.setdefault("HF_HUB_OFFLINE", "1")
        path = model_dir(folder)
        import torch
        from transformers import AutoTokenizer, Owlv2ForObjectDetection, Owlv2ImageProcessorPil

        self.torch = torch
        self.model = Owlv2ForObjectDetection.from_pretrained(path).eval()
        self.processor = Owlv2ImageProcessorPil.from_pretrained(path)
        self.tokenizer = AutoTokenizer.from_pretrained(path)
        self.threshold = threshold
        self.queries: list[str] = []
        self._text: dict[str, object] | None = None

    @property
    def vocabulary(self) -> tuple[str, ...]:
        return tuple(self.queries)

    def set_queries(self, queries: list[str]) -> None:
        """Open vocabulary: the labels it reports are exactly these phrases."""
        self.queries = list(dict.fromkeys(queries))
        self._text = dict(self.tokenizer(self.queries, padding="max_length", truncation=True,
                                         max_length=self.model.config.text_config.max_position_embeddings,
                                         return_tensors="pt")) if self.queries else None

    def detect(self, frame: FrameInput) -> Detections:
        if self._text is None:
            return Detections()
        h, w = frame.rgb.shape[:2]
        pixels = self.processor(images=frame.rgb, return_tensors="pt")["pixel_values"]
        with self.torch.inference_mode():
            out = self.model(pixel_values=pixels, **self._text)
        side = max(h, w)  # boxes are relative to the image padded to a square (bottom and right)
        res = self.processor.post_process_object_detection(out, threshold=self.threshold,
                                                           target_sizes=[(side, side)])[0]
        boxes = res["boxes"].numpy().reshape(-1, 4)
        boxes = np.clip(boxes, 0, [w, h, w, h])
        labels = [self.queries[int(i)] for i in res["labels"]]
        det = Detections(boxes, res["scores"].numpy(), labels)
        return det.select((boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1]))  # none in the padding
