"""tools.keep_results keeps what a command printed, a run folder's small files and where they came from."""

from __future__ import annotations

import json
from pathlib import Path

from tools.keep_results import keep


def test_a_run_folders_files_are_kept_with_their_provenance(tmp_path: Path) -> None:
    script = ("import json, pathlib; d = pathlib.Path('runs/r'); d.mkdir(parents=True); "
              "(d / 'summary.json').write_text(json.dumps({'sr': 0.5})); (d / 'trace.json').write_text('{}'); "
              "print('SR 0.5')")
    out = keep("demo", ["python", "-c", script, "--out", "runs/r"], root=tmp_path)
    assert (out / "output.txt").read_text().strip() == "SR 0.5"
    assert json.loads((out / "summary.json").read_text()) == {"sr": 0.5}
    assert not (out / "trace.json").exists()  # large artefacts stay in the run folder
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["command"].startswith("python -c") and prov["exit_code"] == 0
    assert prov["files"] == ["output.txt", "summary.json"] and "vCPU" in prov["machine"]
