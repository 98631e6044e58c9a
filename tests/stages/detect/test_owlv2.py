"""OWLv2 end to end through transformers with a tiny randomly initialised model saved to a folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.errors import UserError
from stages.detect.base import FrameInput
from stages.detect.owlv2 import Owlv2Detector


def tiny_owlv2(folder: Path) -> Path:
    import torch
    from tokenizers import Tokenizer, models, pre_tokenizers
    from transformers import Owlv2Config, Owlv2ForObjectDetection, Owlv2ImageProcessorPil, PreTrainedTokenizerFast

    torch.manual_seed(0)
    words = ["<pad>", "<unk>", "<s>", "</s>", "a", "couch", "tv", "potted", "plant", "chair"]
    cfg = Owlv2Config(
        text_config={"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                     "vocab_size": len(words), "max_position_embeddings": 8, "pad_token_id": 0,
                     "bos_token_id": 2, "eos_token_id": 3},
        vision_config={"hidden_size": 32, "intermediate_size": 64, "num_hidden_layers": 1, "num_attention_heads": 2,
                       "image_size": 64, "patch_size": 16},
        projection_dim=32)
    Owlv2ForObjectDetection(cfg).eval().save_pretrained(folder)
    Owlv2ImageProcessorPil(size={"height": 64, "width": 64}).save_pretrained(folder)
    tok = Tokenizer(models.WordLevel({w: i for i, w in enumerate(words)}, unk_token="<unk>"))
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", unk_token="<unk>", bos_token="<s>",
                            eos_token="</s>").save_pretrained(folder)
    return folder


def test_tiny_model_detects_with_its_queries_as_labels(tmp_path: Path) -> None:
    det = Owlv2Detector(tiny_owlv2(tmp_path), threshold=0.0)
    rgb = np.random.default_rng(0).integers(0, 255, (48, 80, 3), dtype=np.uint8)
    assert len(det.detect(FrameInput(rgb))) == 0  # no queries yet: nothing to look for
    det.set_queries(["couch", "potted plant"])
    out = det.detect(FrameInput(rgb))
    assert 1 <= len(out) <= 16  # at most one box per 16x16 patch of the 64x64 input
    assert set(out.labels) <= {"couch", "potted plant"}
    assert out.boxes.shape == (len(out), 4) and ((out.scores > 0) & (out.scores <= 1)).all()
    assert (out.boxes[:, 2] > out.boxes[:, 0]).all() and (out.boxes[:, 3] > out.boxes[:, 1]).all()
    assert (out.boxes[:, [0, 2]] <= 80).all() and (out.boxes[:, [1, 3]] <= 48).all()
    assert det.vocabulary == ("couch", "potted plant")


def test_missing_weights_say_what_is_missing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("RTNAV_OWLV2_DIR", raising=False)
    with pytest.raises(UserError, match="no weights folder"):
        Owlv2Detector()
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(UserError, match=r"lacks \['preprocessor_config.json', 'model weights'\]"):
        Owlv2Detector(tmp_path)


def test_the_stage_builds_it_from_its_config(tmp_path: Path) -> None:
    from stages.detect.stage import DetectParams, DetectStage

    p = DetectParams.model_validate({"backend": {"name": "owlv2", "model_dir": str(tiny_owlv2(tmp_path)),
                                                 "threshold": 0.05}})
    DetectStage.check(p)  # the folder is complete
    s = DetectStage.for_test(p, {"H": 48, "W": 80, "K": 4})
    assert isinstance(s.detector, Owlv2Detector) and s.detector.threshold == 0.05 and s.open_set
    s._new_episode("couch")
    assert "couch" in s.detector.vocabulary and s.target_labels == s.detector.vocabulary
