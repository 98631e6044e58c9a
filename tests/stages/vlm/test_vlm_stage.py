"""The VLM stage through `VlmStage.for_test`: ring messages in, one answer per step out."""

from __future__ import annotations

import json
import time

import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.vlm.stage import VlmParams, VlmStage

TRUTH = m.TruthMeta(index=0, episode="0", category="bed", objects=[(3.0, 4.0)], radius_m=1.0)


def req(id: int, kind: str = "verify", deadline_s: float = 5.0, points=((3.0, 4.0),), index: int = 0, seq: int = 1):
    meta = m.VlmRequestMeta(id=id, kind=kind, index=index, target="bed", candidates=[f"thing {i}" for i in
                            range(len(points))], points=list(points),
                            deadline_ns=time.monotonic_ns() + int(deadline_s * 1e9))
    return received(meta=meta, seq=seq)


def oracle_stage(tmp_path, **oracle) -> VlmStage:
    params = {"backend": "oracle", "oracle": {"median_ms": 0, "sigma": 0, "verify_accuracy": 1, **oracle}}
    return VlmStage.for_test(params, run_dir=tmp_path, rate_hz=20)


def test_params_are_typed_and_refuse_unknown_keys() -> None:
    assert VlmParams().backend == "local"
    with pytest.raises(ValueError, match=r"oracle\.medain_ms"):
        VlmParams.model_validate({"backend": "oracle", "oracle": {"medain_ms": 3}})
    with pytest.raises(ValueError, match="backend"):
        VlmParams.model_validate({"backend": "gpt"})


def test_requests_in_answers_out_one_per_step(tmp_path) -> None:
    s = oracle_stage(tmp_path)
    truth = received(meta=TRUTH)
    out = s.step({"requests": [req(1), req(2, points=((0.0, 0.0),), seq=2),
                               req(3, "choose", points=((9.0, 9.0), (3.5, 4.0)), seq=3)], "truth": truth})
    got = [out["answers"].meta]
    for _ in range(3):
        o = s.step({"requests": [], "truth": truth})
        if o:
            got.append(o["answers"].meta)
    by_id = {a.id: a for a in got}
    assert len(got) == 3 and [a.kind for a in got] == ["verify", "verify", "choose"]  # verifies first
    assert by_id[1].p_yes > 0.9 and by_id[2].p_yes < 0.1 and by_id[3].choice == 1
    assert all(a.backend == "oracle" and a.error is None for a in got)
    s.teardown()
    res = json.loads((tmp_path / "results" / "test.json").read_text())["fields"]
    assert res["vlm_calls"] == {"verify": 2, "choose": 1} and res["vlm_backend"] == "oracle (stand-in)"
    assert res["vlm_episodes"]["0"]["vlm_calls"] == {"verify": 2, "choose": 1}


def test_expired_and_superseded_through_the_stage(tmp_path) -> None:
    s = oracle_stage(tmp_path, median_ms=200)
    truth = received(meta=TRUTH)
    steps = [{"requests": [req(1, "choose", points=((1.0, 1.0), (2.0, 2.0))), req(2, deadline_s=0.0, seq=2)],
              "truth": truth},
             {"requests": [req(3, "choose", points=((1.0, 1.0), (2.0, 2.0)), seq=3)], "truth": truth}]
    errors = {}
    for inputs in steps:
        if o := s.step(inputs):
            errors[o["answers"].meta.id] = o["answers"].meta.error
    deadline = time.monotonic() + 5
    while len(errors) < 3 and time.monotonic() < deadline:  # the held answer of 3 comes 200 ms after its stamp
        o = s.step({"requests": [], "truth": truth})
        if o:
            errors[o["answers"].meta.id] = o["answers"].meta.error
        time.sleep(0.02)
    assert errors == {1: "superseded", 2: "expired", 3: None}
    s.teardown()


def test_no_truth_channel_yet_is_an_error_answer_and_the_stage_goes_on(tmp_path) -> None:
    s = oracle_stage(tmp_path)
    a = s.step({"requests": [req(1)], "truth": None})["answers"].meta
    assert (a.error, a.p_yes) == ("unavailable", None)
    a = s.step({"requests": [req(2, seq=2)], "truth": received(meta=TRUTH)})["answers"].meta
    assert a.error is None and a.p_yes > 0.9
    s.teardown()


def test_a_missing_model_file_is_refused_at_check(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"params\.local\.model_path"):
        VlmStage.check(VlmParams.model_validate({"local": {"model_path": str(tmp_path / "none.gguf")}}))
