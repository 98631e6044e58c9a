"""Precision and recall of each verifier's acceptance on the calibration set, per threshold, and the
thresholds the graphs use (chosen here, before any reported run).

    python -m stages.planning.calibrate                        # builds data/calibration/val once, then scores
    python -m stages.planning.calibrate --verifiers detector,oracle --out docs/results/calibration

The set (`stages.planning.calibration_set`): the candidates the agent's detector and object graph
propose on `val` scenes, labelled by the simulator's truth; one row per object, not per question.
Each verifier scores every candidate once:
- `vlm`: the VLM stage's backend of `profiles/rtnav.yaml` (Gemma 3 270M, in process; it reads the
  words, not the picture) asked the planner's verify question; the score is p_yes, and an answer
  that is no answer (`malformed`, an error) is never an acceptance;
- `detector`: the object's best detector score (the `detector` verifier, VLFM's shape);
- `look`: the detector's second, closer look at the best view's crop (`stages.verify.look`: the CPU
  stand-in for the VLM looking at the crop);
- `both`: the look, then the VLM (accepted when both accept);
- `oracle`: the stand-in that answers from the truth (`stages.vlm.backends.oracle`, 95% accuracy).
A threshold's precision is the share of accepted candidates that are the target, its recall the share
of the targets accepted, each with its Wilson 95% interval. The chosen threshold is the one with the
highest recall among those whose precision reaches `--precision` (0.9: the issue's target), ties to
the higher threshold; `both` searches the pairs. `--per-category`: each category's own threshold,
chosen the same way on its candidates alone where it has enough of them (`by_category` of the
`detector` verifier in a graph), and the two rules compared on held-out scenes (5 folds), the way to
choose between them on `val` alone. With it, each category's confusers (`veto` of the `detector`
verifier): other labels of the object graph's votes that mark its false candidates (a toilet also
seen as a sink), judged held out the same way on top of the per-category thresholds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from bench.stats import machine, wilson
from pipeline.errors import UserError
from pipeline.textable import table
from stages.detect.centernet import RUNNER_NAMES, resolve_runner
from stages.planning.calibration_set import Candidate, build_set, read_set, target_labels
from stages.planning.questions import verify_question

VERIFIERS = ("vlm", "detector", "look", "both", "oracle")
SET_DIR = Path("data/calibration/val")
MIN_PER_CATEGORY = 20  # a category's own threshold needs this many candidates (fewer: the global one)
HELD_OUT_FOLDS = 5  # the global and per-category rules compared on scenes held out of their choice
VETO_MIN_FALSE = 3  # a confuser marks at least this many of a category's false candidates
VETO_MAX_TARGET_SHARE = 0.2  # and of the candidates it marks, at most this share are the target
Score = float | None  # None: no answer (never an acceptance)


def question(c: Candidate) -> tuple[str, list[str]]:
    """The planner's verify question about the candidate (its description and competing labels)."""
    return verify_question(c.label, c.score, c.n_views, c.distance_m, c.nearby, c.other_labels,
                           set(target_labels(c.category)))


def vlm_scores(cands: Sequence[Candidate], log: Callable[[str], None]) -> list[Score]:
    from stages.common.messages import VlmRequestMeta
    from stages.vlm.backends.base import Job
    from stages.vlm.backends.local import LocalConfig
    from stages.vlm.errors import VlmFailure

    be = LocalConfig().build(threads=1)
    out: list[Score] = []
    try:
        for i, c in enumerate(cands):
            desc, competing = question(c)
            meta = VlmRequestMeta(id=i, kind="verify", index=0, target=c.category, candidates=[desc],
                                  points=[c.goal], competing=competing, deadline_ns=time.monotonic_ns() + 600 * 10**9)
            try:
                out.append(be.answer(Job(meta, time.monotonic_ns())).p_yes)
            except VlmFailure as exc:
                log(f"vlm: candidate {i}: {exc.kind} (never an acceptance)")
                out.append(None)
    finally:
        be.close()
    return out


def look_scores(cands: Sequence[Candidate], frames: np.ndarray) -> list[Score]:
    from stages.verify.look import LookConfig, Looker

    looker = Looker(LookConfig())
    return [looker.score([(frames[c.frame], c.box)], c.label) for c in cands]


def oracle_scores(cands: Sequence[Candidate]) -> list[Score]:
    from stages.common.messages import TruthMeta, VlmRequestMeta
    from stages.vlm.backends.base import Job
    from stages.vlm.backends.oracle import OracleConfig

    be = OracleConfig().build()
    out: list[Score] = []
    for i, c in enumerate(cands):
        # the object itself, as the planner names it (its core; the set keeps the centroid), not its goal
        meta = VlmRequestMeta(id=i, kind="verify", index=0, target=c.category, candidates=[c.label],
                              points=[(c.centroid[0], c.centroid[2])], deadline_ns=0)
        truth = TruthMeta(index=0, episode="", category=c.category, objects=c.goal_objects, radius_m=c.goal_radius_m)
        out.append(be.answer(Job(meta, 0, truth=truth)).p_yes)
    return out


def accepted_counts(scores: Sequence[Score], truth: Sequence[bool], t: float) -> tuple[int, int]:
    """(true, false) candidates accepted at threshold t."""
    tp = sum(1 for s, y in zip(scores, truth, strict=True) if s is not None and s >= t and y)
    fp = sum(1 for s, y in zip(scores, truth, strict=True) if s is not None and s >= t and not y)
    return tp, fp


def row(tp: int, fp: int, positives: int, **key: float) -> dict:
    p_lo, p_hi = wilson(tp, tp + fp)
    r_lo, r_hi = wilson(tp, positives)
    return {**key, "accepted_true": tp, "accepted_false": fp,
            "precision": tp / (tp + fp) if tp + fp else None, "precision_ci": [p_lo, p_hi] if tp + fp else None,
            "recall": tp / positives if positives else None, "recall_ci": [r_lo, r_hi] if positives else None}


def thresholds_of(scores: Sequence[Score]) -> list[float]:
    """Every distinct score (a threshold between two of them accepts what the upper one does)."""
    return sorted({float(s) for s in scores if s is not None})


def choose(rows: list[dict], precision: float) -> dict | None:
    """The row of highest recall whose precision reaches `precision` (ties: the higher threshold)."""
    ok = [r for r in rows if r["precision"] is not None and r["precision"] >= precision]
    if not ok:
        return None
    return max(ok, key=lambda r: (r["recall"], tuple(v for k, v in r.items() if k.startswith("threshold"))))


def sweep(scores: Sequence[Score], truth: Sequence[bool]) -> list[dict]:
    pos = sum(truth)
    return [row(*accepted_counts(scores, truth, t), pos, threshold=t) for t in thresholds_of(scores)]


def sweep_both(look: Sequence[Score], vlm: Sequence[Score], truth: Sequence[bool]) -> list[dict]:
    """Accepted when the look reaches a and the VLM reaches b, for every pair (a, b)."""
    pos = sum(truth)
    rows = []
    for a in thresholds_of(look):
        passed = [v if lk is not None and lk >= a else None for lk, v in zip(look, vlm, strict=True)]
        for b in thresholds_of(passed):
            rows.append(row(*accepted_counts(passed, truth, b), pos, threshold_look=a, threshold_vlm=b))
    return rows


def per_category(scores: Sequence[Score], cands: Sequence[Candidate], precision: float, fallback: float | None,
                 min_candidates: int = MIN_PER_CATEGORY) -> dict[str, Any]:
    """Each category's own threshold, chosen as the global one is on its candidates alone, where it
    has at least `min_candidates` of them and one reaches `precision`; the others fall back to the
    global threshold. With the set's acceptances under those thresholds (in-sample: optimistic)."""
    out: dict[str, Any] = {"categories": {}}
    chosen_t: dict[str, float] = {}
    for cat in sorted({c.category for c in cands}):
        idx = [i for i, c in enumerate(cands) if c.category == cat]
        truth = [cands[i].truth for i in idx]
        pick = choose(sweep([scores[i] for i in idx], truth), precision) if len(idx) >= min_candidates else None
        if pick is not None:
            chosen_t[cat] = pick["threshold"]
        out["categories"][cat] = {"candidates": len(idx), "targets": sum(truth), "chosen": pick}
    accepted = [s is not None and t is not None and s >= t
                for s, t in zip(scores, (chosen_t.get(c.category, fallback) for c in cands), strict=True)]
    tp = sum(a and c.truth for a, c in zip(accepted, cands, strict=True))
    out["thresholds"] = chosen_t
    out["pooled"] = row(tp, sum(accepted) - tp, sum(c.truth for c in cands))
    return out


def vetoes(cands: Sequence[Candidate]) -> dict[str, list[str]]:
    """Per category, its confusers: the other labels (the object graph's votes) carried by at least
    VETO_MIN_FALSE of its false candidates, where at most VETO_MAX_TARGET_SHARE of the candidates
    carrying them are the target."""
    out: dict[str, list[str]] = {}
    for cat in sorted({c.category for c in cands}):
        mine = [c for c in cands if c.category == cat]
        for lab in sorted({lb for c in mine for lb in c.other_labels}):
            marked = [c for c in mine if lab in c.other_labels]
            false = sum(not c.truth for c in marked)
            if false >= VETO_MIN_FALSE and len(marked) - false <= VETO_MAX_TARGET_SHARE * len(marked):
                out.setdefault(cat, []).append(lab)
    return out


def vetoed(c: Candidate, veto: dict[str, list[str]]) -> bool:
    return any(lab in veto.get(c.category, ()) for lab in c.other_labels)


def held_out(scores: Sequence[Score], cands: Sequence[Candidate], precision: float, folds: int = 5,
             min_candidates: int = MIN_PER_CATEGORY) -> dict[str, dict]:
    """The global rule against the per-category rule (and that with its vetoes), each judged on scenes
    it was not chosen on: the set's scenes dealt into `folds` folds; each fold's candidates accepted
    by the thresholds (and vetoes) the rules choose on the other folds; the acceptances pooled over
    the folds. Every rule pays for its choice the same way, so many small choices cannot flatter one."""
    scenes = sorted({c.scene for c in cands})
    fold_of = {s: i % folds for i, s in enumerate(scenes)}
    accepted: dict[str, list[bool]] = {r: [False] * len(cands) for r in ("global", "per_category", "per_category_veto")}
    for k in range(folds):
        train = [i for i, c in enumerate(cands) if fold_of[c.scene] != k]
        held = [i for i, c in enumerate(cands) if fold_of[c.scene] == k]
        picked = choose(sweep([scores[i] for i in train], [cands[i].truth for i in train]), precision)
        if picked is None:
            continue  # nothing reaches the precision on these folds: this fold accepts nothing
        by_cat = per_category([scores[i] for i in train], [cands[i] for i in train], precision,
                              picked["threshold"], min_candidates)["thresholds"]
        veto = vetoes([cands[i] for i in train])
        for i in held:
            s = scores[i]
            accepted["global"][i] = s is not None and s >= picked["threshold"]
            accepted["per_category"][i] = s is not None and s >= by_cat.get(cands[i].category, picked["threshold"])
            accepted["per_category_veto"][i] = accepted["per_category"][i] and not vetoed(cands[i], veto)
    positives = sum(c.truth for c in cands)
    out = {}
    for rule, acc in accepted.items():
        tp = sum(a and c.truth for a, c in zip(acc, cands, strict=True))
        out[rule] = row(tp, sum(acc) - tp, positives)
    return out


def print_held_out(name: str, result: dict[str, dict], folds: int) -> None:
    print(f"\n{name}, each rule on scenes it was not chosen on ({folds} folds of the set's scenes):")
    for rule, r in result.items():
        print(f"  {rule.replace('_', '-'):17s} precision {fmt_ci(r['precision'], r['precision_ci'])}, "
              f"recall {fmt_ci(r['recall'], r['recall_ci'])} ({r['accepted_true']} true, "
              f"{r['accepted_false']} false accepted)")


def print_per_category(name: str, result: dict[str, Any], fallback: float | None) -> None:
    print(f"\n{name}, per category (own threshold with >= {MIN_PER_CATEGORY} candidates, else the global "
          f"{'-' if fallback is None else f'{fallback:.3f}'}):")
    cells = []
    for cat, r in result["categories"].items():
        ch = r["chosen"]
        cells.append({"c": cat, "n": r["candidates"], "y": r["targets"],
                      "t": "global" if ch is None else f"{ch['threshold']:.3f}",
                      "p": "-" if ch is None else fmt_ci(ch["precision"], ch["precision_ci"]),
                      "r": "-" if ch is None else fmt_ci(ch["recall"], ch["recall_ci"])})
    print(table(cells, [("c", "category", ""), ("n", "candidates", "d"), ("y", "targets", "d"), ("t", "threshold", ""),
                        ("p", "precision [95%]", "s"), ("r", "recall [95%]", "s")]))
    pooled = result["pooled"]
    print(f"  all candidates under these thresholds (in-sample): precision "
          f"{fmt_ci(pooled['precision'], pooled['precision_ci'])}, "
          f"recall {fmt_ci(pooled['recall'], pooled['recall_ci'])} "
          f"({pooled['accepted_true']} true, {pooled['accepted_false']} false accepted)")


def print_vetoes(veto: dict[str, list[str]], scores: Sequence[Score], cands: Sequence[Candidate],
                 thresholds: dict[str, float], fallback: float | None) -> None:
    said = "; ".join(f"{cat}: {', '.join(labs)}" for cat, labs in veto.items()) or "none"
    print(f"  vetoes (a confuser among the other labels: >= {VETO_MIN_FALSE} false candidates carry it, "
          f"<= {VETO_MAX_TARGET_SHARE:.0%} of those carrying it the target): {said}")
    acc = [s is not None and (t := thresholds.get(c.category, fallback)) is not None and s >= t and not vetoed(c, veto)
           for s, c in zip(scores, cands, strict=True)]
    tp = sum(a and c.truth for a, c in zip(acc, cands, strict=True))
    r = row(tp, sum(acc) - tp, sum(c.truth for c in cands))
    print(f"  with them (in-sample): precision {fmt_ci(r['precision'], r['precision_ci'])}, recall "
          f"{fmt_ci(r['recall'], r['recall_ci'])} ({tp} true, {r['accepted_false']} false accepted)")


def fmt_ci(v: float | None, ci: list[float] | None) -> str:
    return "-" if v is None or ci is None else f"{v:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def print_verifier(name: str, rows: list[dict], chosen: dict | None, precision: float, every: float = 0.05) -> None:
    """A row per `every` of threshold (the first at or above it), and the chosen one."""
    shown, last = [], -math.inf
    for r in rows:
        t = r.get("threshold", r.get("threshold_vlm"))
        if t >= last + every:
            shown.append(r)
            last = t
    print(f"\n{name}:")
    if "threshold" in (rows[0] if rows else {}):
        cells = [{"t": r["threshold"], "ok": r["accepted_true"], "bad": r["accepted_false"],
                  "p": fmt_ci(r["precision"], r["precision_ci"]), "r": fmt_ci(r["recall"], r["recall_ci"])}
                 for r in shown]
        print(table(cells, [("t", "threshold", ".3f"), ("ok", "true accepted", "d"), ("bad", "false accepted", "d"),
                            ("p", "precision [95%]", "s"), ("r", "recall [95%]", "s")]))
    if chosen is None:
        print(f"  no threshold reaches precision {precision:.2f}")
    else:
        keys = ", ".join(f"{k} {v:.3f}" for k, v in chosen.items() if k.startswith("threshold"))
        print(f"  chosen: {keys}: precision {fmt_ci(chosen['precision'], chosen['precision_ci'])}, "
              f"recall {fmt_ci(chosen['recall'], chosen['recall_ci'])} "
              f"({chosen['accepted_true']} true, {chosen['accepted_false']} false accepted)")


def score_all(verifiers: Sequence[str], cands: list[Candidate], frames: np.ndarray | None, cache: Path,
              log: Callable[[str], None]) -> dict[str, list[Score]]:
    """Each verifier's scores, from the set's cache when the set has not changed since."""
    key = fingerprint(cache.parent)
    have = json.loads(cache.read_text()) if cache.exists() else {}
    if have.get("fingerprint") != key:
        have = {"fingerprint": key}
    need = {"vlm", "look"} if "both" in verifiers else set()
    out: dict[str, list[Score]] = {}
    for v in [*dict.fromkeys([*need, *verifiers])]:
        if v == "both":
            continue
        if v in have and len(have[v]) == len(cands):
            out[v] = have[v]
            log(f"{v}: scores from {cache} (the same set and verifiers' code)")
            continue
        t = time.monotonic()
        if v == "detector":
            out[v] = [c.score for c in cands]
        elif v == "vlm":
            out[v] = vlm_scores(cands, log)
        elif v == "look":
            if frames is None:
                raise UserError(f"{cache.parent / 'frames.npz'}: absent, and the look's scores are not cached for "
                                f"this set and code: --rebuild the set, or leave `look` and `both` out of --verifiers")
            out[v] = look_scores(cands, frames)
        elif v == "oracle":
            out[v] = oracle_scores(cands)
        log(f"{v}: {len(cands)} candidates scored in {time.monotonic() - t:.0f} s")
        have[v] = out[v]
        cache.write_text(json.dumps(have) + "\n")
    return out


def fingerprint(set_dir: Path) -> str:
    """What the cached scores depend on: the set's candidates and the code and configs that score them."""
    import hashlib

    import stages.planning.questions as q
    import stages.verify.look as look
    import stages.vlm.backends.local as local
    import stages.vlm.prompts as prompts

    h = hashlib.sha256((set_dir / "candidates.jsonl").read_bytes())
    for mod in (q, look, local, prompts):
        h.update(Path(mod.__file__).read_bytes())
    return h.hexdigest()[:16]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", type=Path, default=SET_DIR, help="the calibration set's folder (built if absent)")
    ap.add_argument("--episodes", default="data/objectnav/val/val.json.gz", help="whose scenes the set is built on")
    ap.add_argument("--rebuild", action="store_true", help="build the set again")
    ap.add_argument("--runner", choices=RUNNER_NAMES,
                    help="the CenterNet runner that proposes the set's candidates (default: the graphs', auto-512); "
                         "a set already built by another is refused")
    ap.add_argument("--verifiers", default=",".join(VERIFIERS))
    ap.add_argument("--precision", type=float, default=0.9, help="the wanted share of right acceptances")
    ap.add_argument("--per-category", action="store_true",
                    help="also each category's own threshold (single-threshold verifiers)")
    ap.add_argument("--out", type=Path, help="write summary.json (the tables and the choices) here")
    a = ap.parse_args(argv)
    verifiers = [v.strip() for v in a.verifiers.split(",") if v.strip()]
    try:
        bad = [v for v in verifiers if v not in VERIFIERS]
        if bad:
            raise UserError(f"--verifiers: unknown {', '.join(bad)} (known: {', '.join(VERIFIERS)})")
        if "val_mini" in str(a.episodes) or "test" in Path(a.episodes).name:
            raise UserError(f"--episodes {a.episodes}: calibrate on `val`, never on a reported split")
        if a.rebuild or not (a.set / "candidates.jsonl").exists():
            from stages.sim.assets.catalogue import load_catalogue
            from stages.sim.episodes import read_episodes

            build_set(read_episodes(a.episodes), load_catalogue(), a.set, runner=a.runner or "auto-512",
                      progress=lambda s: print(f"set: {s}"))
        cands, frames, how = read_set(a.set)
        if a.runner is not None and resolve_runner(a.runner) != how["runner"]:
            raise UserError(f"--runner {a.runner} ({resolve_runner(a.runner)}): the set in {a.set} was built by "
                            f"{how['runner']} (--rebuild, or another --set)")
        truth = [c.truth for c in cands]
        print(f"{len(cands)} candidates on {len(how['scenes'])} val scenes ({how['runner']}): {sum(truth)} targets, "
              f"{len(cands) - sum(truth)} not")
        scores = score_all(verifiers, cands, frames, a.set / "scores.json", print)
    except (UserError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary: dict = {"set": how, "candidates": len(cands), "targets": sum(truth), "precision_wanted": a.precision,
                     "machine": machine(), "verifiers": {}}
    for v in verifiers:
        rows = sweep_both(scores["look"], scores["vlm"], truth) if v == "both" else sweep(scores[v], truth)
        chosen = choose(rows, a.precision)
        print_verifier(v, rows, chosen, a.precision)
        summary["verifiers"][v] = {"chosen": chosen, "unanswered": sum(s is None for s in scores.get(v, [])),
                                   "rows": rows if v != "both" else [r for r in rows if r is chosen]}
        if a.per_category and v != "both":
            fallback = chosen["threshold"] if chosen is not None else None
            by_cat = per_category(scores[v], cands, a.precision, fallback)
            print_per_category(v, by_cat, fallback)
            if v == "detector":  # the object graph's votes: what the detector verifier can veto by
                by_cat["veto"] = vetoes(cands)
                print_vetoes(by_cat["veto"], scores[v], cands, by_cat["thresholds"], fallback)
            summary["verifiers"][v]["per_category"] = by_cat
            rules = held_out(scores[v], cands, a.precision, HELD_OUT_FOLDS)
            if v != "detector":  # only the detector verifier has vetoes
                rules.pop("per_category_veto")
            print_held_out(v, rules, HELD_OUT_FOLDS)
            summary["verifiers"][v]["held_out"] = {"folds": HELD_OUT_FOLDS, **rules}
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        (a.out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
