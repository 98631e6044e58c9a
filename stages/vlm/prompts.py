"""Every prompt the VLM stage sends, in one place.

`PAPER_*` are the seed paper's appendix prompts verbatim, for an image-capable model: a verify
request that carries its picture (the candidate's best view, its expanded box in red) goes to a
backend that shows pictures (`openai` through chat) as `PAPER_VERIFY` with the picture. The `*_TEXT`
templates are the words-only questions (a request without a picture, a text-only backend: `local`,
`openai` with `completions`): the planner describes in words what the image would show (detector
and object-graph labels, scores, distances, competing labels), and a small text model needs the
question at the end and a one-word answer asked for explicitly. Each yes/no prompt keeps
the parts shared between candidates first, so an in-process model reuses their evaluation.
"""

from __future__ import annotations

PAPER_SYNONYMS = (
    "Given one indoor object, return a Python list containing zero to two common, unambiguous alternative "
    "names for exactly the same visible physical object. Do not return rooms, associated objects, or "
    "explanations. Object: {target}"
)

PAPER_SYNONYM_CHECK = (
    "A robot is asked to search for: {target}, the indoor object, in a navigation task. It detected the "
    "object {candidate}. The detector is not perfect: it might label the target as the candidate if they "
    "are visually similar, but it might also label an incorrect object as the candidate if only a small "
    "part looks similar. Consider the user's intent in indoor object navigation. Would the user be "
    "satisfied with {candidate}? Respond with exactly one word: yes or no."
)

PAPER_FRONTIER = (
    "You are a navigation selector. Reply with only one allowed integer and no words.\n\n"
    "You are selecting a frontier for ObjectNav.\n\nTarget: {target}\n\n"
    "Each numbered panel is an independent candidate. Red numbers, lines, and arrows are navigation "
    "overlays, not scene objects. The arrow indicates the candidate direction.\n\n"
    "Choose the candidate with the highest expected progress toward the target:\n"
    "- Prefer most semantically relevant direction if there is one.\n"
    "- Otherwise, prefer open, traversable areas that has high potential leading to a semantically "
    "plausible room;\n- Avoid walls, closed doors, dead ends, stairs;\n\n"
    "Return exactly one valid direction number between 1-{n} and no other text."
)

PAPER_VERIFY = (
    "Look at the object inside the red bounding box.\nQuestion: is this object a {target}?\n"
    "Note: similar-looking objects may include {competing_label}.\n"
    "Answer yes only if the boxed object is clearly the target object.\nReturn exactly one word: yes or no."
)

# --- what the stage sends (text only) ---------------------------------------------------------------

SYNONYMS_TEXT = PAPER_SYNONYMS  # already text only: a list of names is generated, not one token

SYNONYM_CHECK_TEXT = PAPER_SYNONYM_CHECK  # one call per candidate name; text only as it stands

FRONTIER_TEXT = (
    "A robot is exploring a home to find a {target}. {context}"
    "It considers one direction to explore next. What the robot sees in that direction: {candidate}\n"
    "Prefer a direction that is semantically relevant to a {target} or leads to a room where a {target} "
    "is usually found; avoid walls, closed doors and dead ends.\n"
    "Question: is this direction a good way to find the {target}? Answer with one word: yes or no."
)

VERIFY_TEXT = (
    "A robot is looking for a {target}. Its object detector reports: {candidate}\n{context}"
    "Answer yes only if the reported object is clearly a {target}.\n"
    "Question: is this object a {target}? Answer with one word: yes or no."
)


# --- few-shot completion prompts for a small base model (the local Gemma 3 270M) ------------------
# It has no chat template and ignores instructions (it answered "yes" to every instruction prompt
# above, p_yes 0.79-0.94 for true and false alike); after two answered examples it follows the
# "Answer: Yes/No" pattern (yes+no mass 0.8-0.99) and separates true from false a little
# (`python -m tools.vlm_probe`; the verify header was picked on those 12 probes: calibrate on `val`).

FEWSHOT_VERIFY = (  # short answered questions about kinds, then the description: the best of 4 headers tried
    "Question: Is a sofa a couch?\nAnswer: Yes\n\nQuestion: Is a lamp a bed?\nAnswer: No\n\n"
    "Question: Is a television a tv?\nAnswer: Yes\n\nQuestion: Is a sink a toilet?\nAnswer: No\n\n"
    "Question: Is a bed a bed?\nAnswer: Yes\n\nQuestion: Is a chair a plant?\nAnswer: No\n\n"
    "{context}Question: The robot sees {candidate}. Is it a {target}?\nAnswer:"
)

FEWSHOT_FRONTIER = (
    "Question: The robot looks for a toilet. In one direction it sees: a small room with a sink and tiles. "
    "Is that a good way to find a toilet?\nAnswer: Yes\n\n"
    "Question: The robot looks for a bed. In one direction it sees: a kitchen with a refrigerator. "
    "Is that a good way to find a bed?\nAnswer: No\n\n"
    "Question: The robot looks for a tv. In one direction it sees: a living room with a couch. "
    "Is that a good way to find a tv?\nAnswer: Yes\n\n"
    "Question: The robot looks for a couch. In one direction it sees: a wall, a dead end. "
    "Is that a good way to find a couch?\nAnswer: No\n\n"
    "{context}Question: The robot looks for a {target}. In one direction it sees: {candidate}. "
    "Is that a good way to find a {target}?\nAnswer:"
)

FEWSHOT_SYNONYM_CHECK = (
    "Question: Is a sofa the same kind of object as a couch?\nAnswer: Yes\n\n"
    "Question: Is a pillow the same kind of object as a bed?\nAnswer: No\n\n"
    "Question: Is a television the same kind of object as a tv?\nAnswer: Yes\n\n"
    "Question: Is a sink the same kind of object as a toilet?\nAnswer: No\n\n"
    "Question: Is a {candidate} the same kind of object as a {target}?\nAnswer:"
)

FEWSHOT_SYNONYMS = (
    "Other names for the same indoor object, as a Python list.\n"
    "Object: couch\nNames: ['sofa']\n\nObject: tv\nNames: ['television', 'tv monitor']\n\n"
    "Object: toilet\nNames: []\n\nObject: {target}\nNames:"
)

STYLES = ("instruct", "fewshot")


def _context(text: str) -> str:
    text = text.strip()
    return f"{text}\n" if text else ""


def verify_prompt(target: str, candidate: str, text: str = "", style: str = "instruct") -> str:
    t = VERIFY_TEXT if style == "instruct" else FEWSHOT_VERIFY
    return t.format(target=_name(target), candidate=_desc(candidate), context=_context(text))


def verify_image_prompt(target: str, competing: list[str] = ()) -> str:
    """`PAPER_VERIFY` for a picture with the candidate in a red box; its "Note" line only when there are
    competing labels (the paper: "included in the prompt when available")."""
    text = PAPER_VERIFY.format(target=_name(target), competing_label=", ".join(_name(c) for c in competing))
    if not competing:
        text = "\n".join(ln for ln in text.split("\n") if not ln.startswith("Note:"))
    return text


def frontier_image_prompt(target: str, n: int) -> str:
    """`PAPER_FRONTIER` for a picture of `n` numbered panels (one per candidate direction)."""
    return PAPER_FRONTIER.format(target=_name(target), n=n)


def frontier_prompt(target: str, candidate: str, text: str = "", style: str = "instruct") -> str:
    """One frontier judged on its own (yes/no): the choice is the best-scored candidate, so any number
    of candidates works and the answer is not one digit token (the reference's cap at 9)."""
    t = FRONTIER_TEXT if style == "instruct" else FEWSHOT_FRONTIER
    return t.format(target=_name(target), candidate=_desc(candidate), context=_context(text))


def synonyms_prompt(target: str, style: str = "instruct") -> str:
    return (SYNONYMS_TEXT if style == "instruct" else FEWSHOT_SYNONYMS).format(target=_name(target))


def synonym_check_prompt(target: str, candidate: str, style: str = "instruct") -> str:
    t = SYNONYM_CHECK_TEXT if style == "instruct" else FEWSHOT_SYNONYM_CHECK
    return t.format(target=_name(target), candidate=_name(candidate))


def _desc(text: str) -> str:
    return text.strip().rstrip(".")


def _name(label: str) -> str:
    """'tv_monitor' -> 'tv monitor': the episode's category as words."""
    return " ".join(label.replace("_", " ").split())
