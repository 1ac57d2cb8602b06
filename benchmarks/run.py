"""Run every benchmark and assemble docs/benchmarks.md.

    PYTHONPATH=src python benchmarks/run.py [--quick] [--only core.py]

Each benchmark script measures its figures side by side in one run and writes its own section
(docs/benchmarks_*.md); this script runs them one after the other and joins the sections
(``--only`` reruns one script and joins its new section with the others' last ones).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = [("core.py", "benchmarks_core.md"), ("perception.py", "benchmarks_perception.md"), ("twin.py", "benchmarks_twin.md")]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", choices=[script for script, _ in SCRIPTS], help="rerun this script only")
    args = ap.parse_args()
    parts = ["# Benchmarks", "",
             "Measured with `PYTHONPATH=src python benchmarks/run.py` on a shared 2-core machine: figures move",
             "with the machine's load, ratios measured side by side in one run much less.", ""]
    failed = []
    for script, section in SCRIPTS:
        path = ROOT / "benchmarks" / script
        if not path.exists():
            continue
        cmd = [sys.executable, str(path)] + (["--quick"] if args.quick and script == "core.py" else [])
        if args.only in (None, script):
            print(f"== {script}", flush=True)
            if subprocess.run(cmd, cwd=ROOT).returncode != 0:
                failed.append(script)
                continue
        md = ROOT / "docs" / section
        if md.exists():
            parts += [md.read_text().strip(), ""]
    (ROOT / "docs" / "benchmarks.md").write_text("\n".join(parts) + "\n")
    print(f"wrote {ROOT / 'docs' / 'benchmarks.md'}" + (f"; failed: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
