"""The VLM stage through `VlmStage.for_test`: ring messages in, one answer per step out."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.vlm.backends.local import LocalConfig
from stages.vlm.backends.openai_api import OpenAIConfig
from stages.vlm.backends.oracle import OracleBackend, OracleConfig
from stages.vlm.stage import VlmParams, VlmStage
from tests.stages.vlm.helpers import req

TRUTH = m.TruthMeta(index=0, episode="0", category="bed", objects=[(3.0, 4.0)], radius_m=1.0)


def oracle_stage(tmp_path, **oracle) -> VlmStage:
    params = {"backend": {"name": "oracle", "median_ms": 0, "sigma": 0, "verify_accuracy": 1, **oracle}}
    return VlmStage.for_test(params, run_dir=tmp_path, rate_hz=20)


def test_params_are_typed_and_refuse_unknown_keys() -> None:
    assert VlmParams().backend == LocalConfig()
    with pytest.raises(ValueError, match=r"backend\.oracle\.medain_ms"):
        VlmParams.model_validate({"backend": {"name": "oracle", "medain_ms": 3}})
    with pytest.raises(ValueError, match=r"backend\.oracle\.n_ctx"):  # another backend's key
        VlmParams.model_validate({"backend": {"name": "oracle", "n_ctx": 512}})
    with pytest.raises(ValueError, match="backend"):
        VlmParams.model_validate({"backend": "gpt"})
    with pytest.raises(ValueError, match="backend"):
        VlmParams.model_validate({"backend": {"median_ms": 3}})  # no name


@pytest.mark.parametrize(("given", "expected"), [
    ("oracle", OracleConfig()),  # a bare name is short for {name: NAME}
    ({"name": "oracle", "median_ms": 5}, OracleConfig(median_ms=5)),
    ({"name": "openai", "concurrency": 4}, OpenAIConfig(concurrency=4)),
    ({"name": "local", "n_ctx": 512}, LocalConfig(n_ctx=512)),
])
def test_the_backend_is_chosen_by_name(given, expected) -> None:
    assert VlmParams.model_validate({"backend": given}).backend == expected


def test_a_backend_keeps_its_config() -> None:
    cfg = OracleConfig(median_ms=5)
    be = cfg.build()
    assert isinstance(be, OracleBackend) and be.cfg is cfg


def test_a_backend_library_loads_only_when_chosen() -> None:
    code = ("import sys; from stages.vlm.stage import VlmParams, VlmStage; "
            "p = VlmParams.model_validate({'backend': 'oracle'}); VlmStage.check(p); p.backend.build().close(); "
            "print(sorted(n for n in ('llama_cpp', 'openai') if n in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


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
    with pytest.raises(ValueError, match=r"params\.backend\.model_path"):
        VlmStage.check(VlmParams.model_validate({"backend": {"name": "local",
                                                             "model_path": str(tmp_path / "none.gguf")}}))


def records(tmp_path) -> dict[int, dict]:
    """The stage's episodes rows, the last of each key (as the run's episodes.jsonl joins them)."""
    rows = [json.loads(ln) for ln in (tmp_path / "records" / "episodes" / "test.jsonl").read_text().splitlines()]
    return {r.pop("key"): r for r in rows}


def test_the_episodes_records_come_from_the_service_stats(tmp_path) -> None:
    s = oracle_stage(tmp_path)
    truth = received(meta=TRUTH)
    s.step({"requests": [req(1), req(2, "choose", points=((9.0, 9.0), (3.5, 4.0)), seq=2),
                         req(3, deadline_s=0.0, seq=3)], "truth": truth})
    for _ in range(3):
        s.step({"requests": [], "truth": truth})
    assert not (tmp_path / "records").exists()  # episode 0 is still on
    truth1 = received(meta=TRUTH.model_copy(update={"index": 1, "episode": "1"}), seq=2)
    s.step({"requests": [req(4, index=1, seq=4)], "truth": truth1})  # episode 1 starts: episode 0's row
    first = records(tmp_path)
    assert set(first) == {0}
    assert first[0] == {"vlm_calls": {"verify": 2, "choose": 1}, "vlm_errors": {"expired": 1},
                        "vlm_latency_p50_ms": first[0]["vlm_latency_p50_ms"],
                        "vlm_latency_p95_ms": first[0]["vlm_latency_p95_ms"], "vlm_expired": 1}
    assert 0 <= first[0]["vlm_latency_p50_ms"] <= first[0]["vlm_latency_p95_ms"] < 1000
    s.teardown()  # and every episode's at the end
    last = records(tmp_path)
    assert last[1]["vlm_calls"] == {"verify": 1} and last[1]["vlm_errors"] == {} and last[1]["vlm_expired"] == 0
    assert last[0] == first[0]
    stats = s.service.stats.fields()["vlm_episodes"]  # the same figures as the results hook's
    assert {int(k): v for k, v in stats.items()} == {i: {k: v for k, v in r.items() if k != "vlm_expired"}
                                                     for i, r in last.items()}


def test_an_episode_without_requests_gets_an_empty_row(tmp_path) -> None:
    s = oracle_stage(tmp_path)
    s.step({"requests": [], "truth": received(meta=TRUTH)})
    s.teardown()
    assert records(tmp_path) == {0: {"vlm_calls": {}, "vlm_errors": {}, "vlm_latency_p50_ms": None,
                                     "vlm_latency_p95_ms": None, "vlm_expired": 0}}
