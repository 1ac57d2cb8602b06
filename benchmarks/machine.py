"""The machine a benchmark ran on, and writing a benchmark page (no optional imports here)."""

from __future__ import annotations

import os
import platform
import tempfile
from pathlib import Path

import numpy as np


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def basic_info() -> dict[str, str]:
    """CPU model, cores, Python, numpy and the platform."""
    return {"CPU": cpu_model(), "cores": str(os.cpu_count()), "Python": platform.python_version(),
            "numpy": np.__version__, "platform": platform.platform()}


def write_page(path: str | Path, text: str) -> None:
    """Write a page whole or not at all (a temporary sibling, then renamed): called once everything
    was measured, so a benchmark that fails or is interrupted leaves the previous page as it was."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
