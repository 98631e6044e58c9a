"""What goes over the wire when a verify request carries its picture: the planner's request, as the
VLM stage reads it off the ring, sent by the `openai` backend to a scripted OpenAI-compatible server
on 127.0.0.1 (helpers.FakeOpenAI): the paper's verify prompt with the competing labels, then the
picture as a PNG data URL that decodes to the candidate's best view with its expanded red box; a
choose as its numbered panels with the paper's frontier prompt, answered by a number. The text-only
paths (`completions`, the `local` model, the `oracle` stand-in) get the words alone."""

from __future__ import annotations

import base64
import time
from collections.abc import Iterator

import cv2
import numpy as np
import pytest

from pipeline.stage import received
from stages.common import messages as m
from stages.common.robot import heading_to
from stages.planning.pictures import LINE_PX, choose_picture, expand_box, into
from stages.vlm import prompts
from stages.vlm.backends.base import Job, ModelBackend, ModelConfig
from stages.vlm.backends.local import LocalBackend
from stages.vlm.backends.oracle import OracleBackend
from stages.vlm.stage import VlmStage
from tests.stages.builders import (
    LOOK_H,
    LOOK_W,
    candidate,
    look,
    noise_frame,
    objects_with_views,
    planner_with_pictures,
    state,
)
from tests.stages.vlm.helpers import FakeOpenAI, chat_reply

RED = np.array([255, 0, 0], np.uint8)


@pytest.fixture
def fake() -> Iterator[FakeOpenAI]:
    server = FakeOpenAI([chat_reply({" Yes": 0.9, " No": 0.1})])
    yield server
    server.stop()


def planner_request(frame: np.ndarray, box=(100.0, 80.0, 180.0, 150.0)):
    """The verify request the planner writes for a candidate whose best view is `frame` (row 0)."""
    views = np.zeros((2, *frame.shape), np.uint8)
    views[0] = frame
    out = planner_with_pictures().step({"state": state(0), "frontiers": None, "nav_status": None, "vlm_answers": [],
                          "objects": objects_with_views([candidate(box=box, other_labels=("bed",))], views)})
    (req,) = out["vlm_requests"]
    return received(req.arrays, req.meta)


def ask(stage: VlmStage, request) -> object:
    stage.step({"requests": [request], "truth": None})
    end = time.monotonic() + 20
    while time.monotonic() < end:
        out = stage.step({"requests": [], "truth": None})
        if out is not None:
            return out["answers"].meta
        time.sleep(0.01)
    raise AssertionError("no answer")


def test_the_server_receives_the_candidates_view_with_its_red_box(fake: FakeOpenAI) -> None:
    frame = noise_frame()
    stage = VlmStage.for_test({"backend": {"name": "openai", "base_url": fake.base_url, "model": "m"}})
    a = ask(stage, planner_request(frame))
    stage.teardown()
    assert a.error is None and a.p_yes == pytest.approx(0.9)
    (body,) = fake.received
    text, image = body["messages"][0]["content"]
    assert text == {"type": "text", "text": prompts.verify_image_prompt("couch", ["bed"])}
    assert "red bounding box" in text["text"] and "may include bed" in text["text"]
    head, data = image["image_url"]["url"].split(",", 1)
    assert image["type"] == "image_url" and head == "data:image/png;base64"
    pic = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert pic.shape == frame.shape
    x1, y1, x2, y2 = expand_box((100, 80, 180, 150), 320, 240)
    for edge in (pic[y1, x1:x2 + 1], pic[y2, x1:x2 + 1], pic[y1:y2 + 1, x1], pic[y1:y2 + 1, x2]):
        assert (edge == RED).all()  # the expanded box's border is red
    inner = (slice(y1 + LINE_PX, y2 + 1 - LINE_PX), slice(x1 + LINE_PX, x2 + 1 - LINE_PX))
    assert np.array_equal(pic[inner], frame[inner])  # what it holds is the frame's own pixels
    assert np.array_equal(pic[:, : x1], frame[:, : x1]) and np.array_equal(pic[y2 + 1:], frame[y2 + 1:])
    assert not (pic[y1 - 1, x1:x2 + 1] == RED).all(axis=-1).any()  # the box drawn at the expanded bounds, no wider


def test_completions_send_the_words_alone(fake: FakeOpenAI) -> None:
    fake.replies = [chat_reply({" Yes": 0.9, " No": 0.1})]
    stage = VlmStage.for_test({"backend": {"name": "openai", "base_url": fake.base_url, "model": "m",
                                           "endpoint": "completions"}})
    ask(stage, planner_request(noise_frame()))
    stage.teardown()
    (body,) = fake.received
    assert isinstance(body["prompt"], str) and "base64" not in body["prompt"]
    assert "Its object detector reports: a couch" in body["prompt"]  # the words-only prompt


def test_text_only_backends_get_the_words_and_ignore_the_picture() -> None:
    assert not LocalBackend.sees_images and not OracleBackend.sees_images

    class Recorder(ModelBackend):
        cfg = ModelConfig()

        def __init__(self) -> None:
            self.prompts: list[tuple[str, bool]] = []

        def p_yes(self, prompt: str, job: Job) -> float:
            self.prompts.append((prompt, job.image is not None))
            return 0.5

    r = planner_request(noise_frame())
    b = Recorder()
    b.answer(Job(r.meta, 0, image=r.arrays["image"]))
    ((prompt, had_image),) = b.prompts
    assert had_image and prompt == prompts.verify_prompt("couch", r.meta.candidates[0], r.meta.text)


def test_a_choose_goes_as_its_numbered_panels_with_the_papers_prompt(fake: FakeOpenAI) -> None:
    fake.replies = [chat_reply({" 2": 0.7, " 1": 0.2, " 3": 0.05})]
    rgb = np.stack([noise_frame(LOOK_H, LOOK_W, seed=s) for s in range(4)])
    points = [(0.0, -2.0), (2.0, -2.0), (-3.0, 0.0)]
    pic, im = choose_picture(points, [look(0, 1), look(1, 2, yaw=heading_to(1.0, 0.0))], rgb, 240, 320)
    meta = m.VlmRequestMeta(id=3, kind="choose", index=0, target="toilet", candidates=["a", "b", "c"],
                            points=points, image=im, deadline_ns=time.monotonic_ns() + int(10e9))
    stage = VlmStage.for_test({"backend": {"name": "openai", "base_url": fake.base_url, "model": "m"}})
    a = ask(stage, received({"image": into((240, 320, 3), pic)}, meta))
    stage.teardown()
    assert a.error is None and a.choice == 1 and a.probs == pytest.approx([0.2 / 0.95, 0.7 / 0.95, 0.05 / 0.95])
    (body,) = fake.received  # one question for every candidate, not one each
    text, image = body["messages"][0]["content"]
    assert text["text"] == prompts.frontier_image_prompt("toilet", 3) and "between 1-3" in text["text"]
    data = image["image_url"]["url"].split(",", 1)[1]
    sent = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    assert np.array_equal(sent, pic)
