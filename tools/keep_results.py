"""Keep a figure's evidence under `docs/results/NAME/`: the command is run here, and what it wrote
is committed beside the document that quotes it, with where it came from.

    python -m tools.keep_results NAME -- python -m bench.transport --seconds 3
    python -m tools.keep_results NAME -- python -m pipeline run profiles/rtnav.yaml --episodes F --out runs/x
    python -m tools.keep_results NAME --eval runs/eval-test   # an eval folder, run on its own (hours)

Kept: `output.txt` (what the command printed, progress lines aside), and for a `pipeline run` its
run folder's small files (`summary.json`, `episodes.jsonl`, `profile.json`, `graph.yaml`, a lockstep
run's `lockstep.json`, and `decisions.jsonl` when under 2 MB); `provenance.json` says the commit (and whether
the tree had uncommitted changes), the machine, the command, the date and how long it took.
With `--eval DIR`: an eval folder's `eval.json` (its command, commit and machine), `table.json`,
`report.md` with its PNGs and their JSON, and per run its marker and small files, and the episode pictures.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

from pipeline.machine import cpu_line

ROOT = Path(__file__).resolve().parents[1]
RUN_FILES = ("summary.json", "episodes.jsonl", "profile.json", "graph.yaml", "lockstep.json")
LARGER = ("decisions.jsonl",)
MAX_LARGER = 2 << 20


def _git(root: Path, *args: str) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, cwd=root).stdout.strip()


def machine() -> str:
    mem_gib = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return f"{os.cpu_count()} vCPU {cpu_line()}, {mem_gib:.0f} GiB"


def run_dir_of(command: list[str]) -> Path | None:
    """The run folder of a `pipeline run` command (its --out), also where the command is a shell
    string (`unshare --net sh -c "... --out runs/x"`)."""
    for words in (command, *(shlex.split(arg) for arg in command if " --out " in arg)):
        if "--out" in words[:-1]:
            return Path(words[words.index("--out") + 1])
    return None


def keep(name: str, command: list[str], root: Path = ROOT) -> Path:
    """Run `command` (`python` means this interpreter) in `root` and keep its evidence."""
    shown = " ".join(command)
    if command and command[0] == "python":
        command = [sys.executable, *command[1:]]
    out = root / "docs" / "results" / name
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    commit = _git(root, "rev-parse", "HEAD")  # what runs: taken before, as the tree may move on meanwhile
    dirty = bool(_git(root, "status", "--porcelain", "--untracked-files=no"))
    t0 = time.monotonic()
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=root)
    interrupted = False
    try:
        stdout, stderr = proc.communicate()
    except KeyboardInterrupt:
        # Ctrl-C: the command stops in its own way (a run's supervisor frees its shared memory and
        # leaves its folder complete); never killed half-way, as subprocess.run would after 0.25 s
        interrupted = True
        proc.send_signal(signal.SIGINT)  # if the signal was ours alone; a second one changes nothing
        stdout, stderr = proc.communicate()
    seconds = time.monotonic() - t0
    (out / "output.txt").write_text(stdout + (f"\n[stderr]\n{stderr[-4000:]}" if proc.returncode else ""))
    run_dir = run_dir_of(command)
    kept = ["output.txt"]
    if run_dir is not None:
        for f in RUN_FILES + LARGER:
            src = root / run_dir / f
            if src.is_file() and (f in RUN_FILES or src.stat().st_size <= MAX_LARGER):
                if src.resolve() != (out / f).resolve():  # a command that wrote straight into `out`
                    shutil.copy2(src, out / f)
                kept.append(f)
    provenance = {"command": shown, "commit": commit, "uncommitted_changes": dirty,
                  "machine": machine(), "date": datetime.now(UTC).isoformat(timespec="seconds"),
                  "wall_s": round(seconds, 1), "exit_code": proc.returncode, "files": kept}
    if interrupted:
        provenance["interrupted"] = True
    (out / "provenance.json").write_text(json.dumps(provenance, indent=2) + "\n")
    return out


EVAL_TOP = ("eval.json", "table.json", "report.md")


def keep_eval(name: str, folder: Path, root: Path = ROOT) -> Path:
    """Copy an eval folder's small files (same layout) to docs/results/NAME; returns it."""
    src = folder if folder.is_absolute() else root / folder
    if not (src / "eval.json").is_file():
        raise SystemExit(f"keep_results: {folder}: no eval.json (not an eval folder)")
    out = root / "docs" / "results" / name
    if out.exists():
        shutil.rmtree(out)
    wanted = [src / f for f in EVAL_TOP] + sorted(src.glob("*.png")) + sorted(src.glob("*.json"))
    for cell in sorted(p for p in src.glob("*/*") if p.is_dir()):
        wanted += sorted(cell.glob("r[0-9]*.json")) + sorted(cell.glob("episodes/*.png"))
        for run in sorted(p for p in cell.glob("r[0-9]*") if p.is_dir()):
            wanted += [run / f for f in RUN_FILES]
            wanted += [f for f in (run / g for g in LARGER) if f.is_file() and f.stat().st_size <= MAX_LARGER]
    for f in dict.fromkeys(wanted):
        if f.is_file():
            rel = f.relative_to(src)
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, out / rel)
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 3 and argv[1] == "--eval":
        out = keep_eval(argv[0], Path(argv[2]))
        print(f"{out.relative_to(ROOT)}: {sum(1 for f in out.rglob('*') if f.is_file())} files")
        return 0
    if "--" not in argv:
        print("usage: python -m tools.keep_results NAME -- COMMAND ... | NAME --eval DIR", file=sys.stderr)
        return 2
    split = argv.index("--")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("name")
    args = ap.parse_args(argv[:split])
    out = keep(args.name, argv[split + 1:])
    code = json.loads((out / "provenance.json").read_text())["exit_code"]
    print(f"{out.relative_to(ROOT)}: exit {code}")
    return code


if __name__ == "__main__":
    sys.exit(main())
