"""p_yes of a backend on a few verify questions whose answer is known, and its latency per call.

    python -m tools.vlm_probe                      # the local Gemma model, in process
    python -m tools.vlm_probe --backend openai --base-url http://127.0.0.1:8000/v1
    python -m tools.vlm_probe --backend openai --endpoint completions --prompt-style fewshot  # llama.cpp + Gemma

What the planner needs to set its per-backend acceptance threshold (a start: calibrate on `val`
episodes). Each line: truth, p_yes, ms, the question's target and description.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from stages.common.messages import VlmRequestMeta
from stages.vlm.backends.base import Job
from stages.vlm.errors import VlmFailure

# (target, what the detector reports, the truth)
PROBES: list[tuple[str, str, bool]] = [
    ("bed", "a bed (detector score 0.82), 2.1 m ahead, seen in 4 views; other labels here: pillow", True),
    ("toilet", "a toilet (score 0.74), 1.5 m to the left, in a small room with a sink and a bathtub", True),
    ("tv_monitor", "a tv (score 0.81), 3.0 m ahead, on a low cabinet facing a couch", True),
    ("couch", "a couch (score 0.46), 2.5 m ahead; competing label: bed (score 0.20)", True),
    ("plant", "a potted plant (score 0.34), 1.8 m to the right, beside a window", True),
    ("chair", "a chair (score 0.55), 1.2 m ahead, next to a dining table", True),
    ("bed", "a refrigerator (score 0.77), 2.0 m ahead, in the kitchen", False),
    ("toilet", "a chair (score 0.62), 1.5 m ahead, next to a desk", False),
    ("tv_monitor", "a potted plant (score 0.51), 2.2 m to the left", False),
    ("couch", "a bathtub (score 0.58), 1.6 m ahead, in a bathroom", False),
    ("plant", "a lamp (score 0.40), 2.4 m ahead, on a bedside table", False),
    ("chair", "a toilet (score 0.70), 1.1 m ahead, in a bathroom", False),
]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=["local", "openai"], default="local")
    ap.add_argument("--base-url", default="http://127.0.0.1:8000/v1")
    ap.add_argument("--model", default="gemma3-270m")
    ap.add_argument("--endpoint", choices=["chat", "completions"], default="chat")
    ap.add_argument("--prompt-style", choices=["instruct", "fewshot"], default="instruct")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    t0 = time.monotonic()
    if a.backend == "local":
        from stages.vlm.backends.local import LocalBackend, LocalConfig

        be = LocalBackend(LocalConfig(), threads=a.threads)
    else:
        from stages.vlm.backends.openai_api import OpenAIBackend, OpenAIConfig

        be = OpenAIBackend(OpenAIConfig(base_url=a.base_url, model=a.model, timeout_s=30, endpoint=a.endpoint,
                                        prompt_style=a.prompt_style))
    load_s = time.monotonic() - t0
    rows = []
    for i, (target, desc, truth) in enumerate(PROBES):
        meta = VlmRequestMeta(id=i, kind="verify", index=0, target=target, candidates=[desc],
                              deadline_ns=time.monotonic_ns() + 60 * 10**9)
        t = time.monotonic()
        try:
            p = be.answer(Job(meta, time.monotonic_ns())).p_yes
        except VlmFailure as exc:
            p = exc.kind
        rows.append({"truth": truth, "p_yes": p, "ms": round((time.monotonic() - t) * 1e3, 1), "target": target,
                     "candidate": desc})
    be.close()
    if a.json:
        print(json.dumps({"backend": a.backend, "load_s": round(load_s, 2), "rows": rows}, indent=1))
        return
    print(f"backend {a.backend}, load {load_s:.2f} s")
    for r in rows:
        p = f"{r['p_yes']:.3f}" if isinstance(r["p_yes"], float) else r["p_yes"]
        print(f"{'yes' if r['truth'] else 'no ':4} {p:>9} {r['ms']:7.0f} ms  {r['target']}: {r['candidate']}")
    ok = [r for r in rows if isinstance(r["p_yes"], float)]
    for truth in (True, False):
        ps = [r["p_yes"] for r in ok if r["truth"] is truth]
        if ps:
            print(f"truth {'yes' if truth else 'no'}: p_yes min {min(ps):.3f} median {np.median(ps):.3f} "
                  f"max {max(ps):.3f}")
    print(f"latency per call: median {np.median([r['ms'] for r in rows]):.0f} ms")


if __name__ == "__main__":
    main()
