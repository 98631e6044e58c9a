"""Reading OpenAI-style replies without a server: first-token logprobs of chat and completions replies,
replies that do not answer (malformed), and the image parts (PNG, lossless; JPEG)."""

from __future__ import annotations

import base64
import math
from types import SimpleNamespace as NS

import cv2
import numpy as np
import pytest

from stages.vlm.backends.openai_api import first_token_top, image_part, reply_text
from stages.vlm.errors import VlmFailure
from stages.vlm.scoring import p_yes_from_top


def chat_reply(top: list[tuple[str, float]]) -> NS:
    tl = [NS(token=t, logprob=math.log(p)) for t, p in top]
    return NS(choices=[NS(logprobs=NS(content=[NS(token=top[0][0], logprob=tl[0].logprob, top_logprobs=tl)]),
                          message=NS(content=top[0][0]), finish_reason="length")])


def test_chat_and_completions_replies() -> None:
    top = first_token_top(chat_reply([("Yes", 0.5), (" no", 0.25), ("Answer", 0.25)]))
    assert p_yes_from_top(top) == pytest.approx(2 / 3)
    compl = NS(choices=[NS(logprobs=NS(content=None, top_logprobs=[{" No": math.log(0.6), " Yes": math.log(0.2)}]),
                           text=" No")])
    assert p_yes_from_top(first_token_top(compl)) == pytest.approx(0.25)


@pytest.mark.parametrize("reply", [
    NS(choices=[]),  # no choices
    NS(choices=[NS(logprobs=None)]),  # logprobs not returned (a server that ignores the option)
    NS(choices=[NS(logprobs=NS(content=[], top_logprobs=[]))]),  # empty
    # a first token with an empty top_logprobs: the sampled " Yes" alone is no answer (it was read as 1.00)
    NS(choices=[NS(logprobs=NS(content=[NS(token=" Yes", logprob=math.log(0.4), top_logprobs=[])]))]),
    NS(choices=[NS(logprobs=NS(content=None, top_logprobs=[{}]))]),  # completions, an empty first position
])
def test_replies_without_a_first_token_are_malformed(reply) -> None:
    with pytest.raises(VlmFailure) as e:
        first_token_top(reply)
    assert e.value.kind == "malformed"


def test_an_answer_that_is_neither_yes_nor_no_is_malformed() -> None:
    top = first_token_top(chat_reply([("Answer", 0.6), ("The", 0.3)]))
    with pytest.raises(VlmFailure, match="neither yes nor no") as e:
        p_yes_from_top(top)
    assert e.value.kind == "malformed"


def test_empty_generated_text_is_malformed() -> None:
    with pytest.raises(VlmFailure):
        reply_text(NS(choices=[NS(message=NS(content=""))]))
    assert reply_text(NS(choices=[NS(text="['sofa']", message=None)])) == "['sofa']"


def test_image_part_is_a_png_data_url_of_the_image_and_jpeg_on_request() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    rgb[..., 0] = 200  # red
    part = image_part(rgb)
    assert part["type"] == "image_url"
    head, data = part["image_url"]["url"].split(",", 1)
    assert head == "data:image/png;base64"
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(bgr[..., ::-1], rgb)  # lossless, RGB order kept
    head, data = image_part(rgb, "jpeg")["image_url"]["url"].split(",", 1)
    assert head == "data:image/jpeg;base64"
    bgr = cv2.imdecode(np.frombuffer(base64.b64decode(data), np.uint8), cv2.IMREAD_COLOR)
    assert bgr.shape == (24, 32, 3) and bgr[..., 2].mean() > 180
