"""The progress line of `python -m pipeline run` on a terminal: how far the run is, one line that updates.

A stage says how far it is with `ctx.write_progress(done, total, unit, figures)` (the sim: episodes
done of its episode list, and the running success rate), which writes `RUN/progress/<stage>.json`.
The supervisor polls those files (twice a second, once every stage is set up) and shows the first
stage's (by name) through tqdm:

    episodes 3/30, SR 0.667 [01:00 elapsed, 09:00 left]

elapsed from when every stage was set up, the time left from the average pace so far. The runtime
knows no robot: the unit and the figures are the stage's.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from tqdm import tqdm

BAR_FORMAT = "{desc} {n_fmt}/{total_fmt}{postfix} [{elapsed} elapsed, {remaining} left]"
OPEN_FORMAT = "{desc} {n_fmt}{postfix} [{elapsed} elapsed]"  # no total: nothing to estimate
POLL_S = 0.5


@dataclass(frozen=True)
class Progress:
    done: int
    total: int | None
    unit: str = "items"
    figures: Mapping[str, str] = field(default_factory=dict)


def _postfix(figures: Mapping[str, str]) -> str:
    return ", ".join(f"{k} {v}" for k, v in figures.items())


def format_line(p: Progress, elapsed_s: float, initial: int = 0) -> str:
    """The line shown for `p` `elapsed_s` seconds after the line appeared with `initial` done (what the
    live line shows, as a pure function); the time left is at the pace since then."""
    return tqdm.format_meter(p.done, p.total, elapsed_s, prefix=p.unit, bar_format=_format(p),
                             postfix=_postfix(p.figures), initial=initial)


def _format(p: Progress) -> str:
    return OPEN_FORMAT if p.total is None else BAR_FORMAT


def read_progress(run_dir: Path) -> Progress | None:
    """The first stage's (by name) progress file of the run, or None while no stage has written one."""
    folder = run_dir / "progress"
    for path in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            doc = json.loads(path.read_text())
            return Progress(int(doc["done"]), None if doc.get("total") is None else int(doc["total"]),
                            str(doc.get("unit", "items")), {str(k): str(v) for k, v in doc.get("figures", {}).items()})
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            continue  # a file being replaced, or not one of ours
    return None


def _size() -> os.terminal_size:
    """The terminal's size now; 80 x 24 where it reports none (tqdm would then show nothing)."""
    return shutil.get_terminal_size()


class ProgressLine:
    """The live line on `file` (a terminal): created at the first progress a stage reports."""

    def __init__(self, run_dir: Path, file: TextIO):
        self.run_dir, self.file = run_dir, file
        self.bar: tqdm | None = None
        self.next_poll = 0.0

    def poll(self, now: float) -> None:
        """Read the progress files (at most every POLL_S) and redraw the line."""
        if now < self.next_poll:
            return
        self.next_poll = now + POLL_S
        p = read_progress(self.run_dir)
        if p is None:
            return
        if self.bar is None:
            size = _size()
            self.bar = tqdm(total=p.total, initial=p.done, desc=p.unit, bar_format=_format(p), file=self.file,
                            leave=False, smoothing=0, ncols=size.columns, nrows=size.lines, mininterval=0)
        self.bar.total, self.bar.bar_format = p.total, _format(p)
        self.bar.ncols, self.bar.nrows = _size()
        self.bar.n = p.done
        self.bar.set_postfix_str(_postfix(p.figures), refresh=False)
        self.bar.refresh()

    def close(self) -> None:
        """Take the line off the terminal (what the run prints next starts on a clean line)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
