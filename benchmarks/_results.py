"""Results files of the documents' measured numbers: ``docs/results/NAME.json``, each written by a script.

A file holds ``{"name", "provenance", "data"}``. ``provenance`` says how to get the numbers again and where they
came from: the command, the git commit (and the tracked files changed since, if any; other results files are
outputs, not the code that measured, and do not count), the UTC date, the Python,
Pinocchio and hybridctl versions, the machine's cores and load average. Timings are only comparable within one
file: they depend on the machine and its load at that date.
"""

from __future__ import annotations

import datetime
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), *args], capture_output=True, text=True,
                              check=True).stdout.rstrip()  # not lstrip: a status line starts with a space
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance(command: str) -> dict:
    """Where a result comes from (call it when the measurement starts)."""
    import pinocchio

    import hybridctl

    status = _git("status", "--porcelain", "-z", "--untracked-files=no")  # -z: no quoting, nothing stripped
    changed = None if status == "unknown" else sorted(
        path for path in (entry[3:] for entry in status.split("\0") if len(entry) > 3)
        if not path.startswith("docs/results/"))
    return {
        "command": command,
        "commit": _git("rev-parse", "HEAD"),
        "uncommitted_changes": bool(changed) if changed is not None else None,
        "changed_files": changed,
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "python": platform.python_version(),
        "pinocchio": pinocchio.__version__,
        "hybridctl": hybridctl.__version__,
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }


def command_line() -> str:
    """The command that is running, as typed from the repository root."""
    script = Path(sys.argv[0]).resolve()
    try:
        script = script.relative_to(ROOT)
    except ValueError:
        pass
    return " ".join(["python", str(script), *sys.argv[1:]])


def write(path, name: str, data: dict, prov: dict) -> Path:
    """Write one results file (sorted keys, so that a re-run diffs cleanly)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps({"name": name, "provenance": prov, "data": data}, indent=1, sort_keys=True,
                      allow_nan=True) + "\n"
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
    print(f"wrote {path}")
    return path


def load(name: str) -> dict:
    return json.loads((RESULTS / f"{name}.json").read_text(encoding="utf-8"))
