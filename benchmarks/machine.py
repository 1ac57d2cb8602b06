"""The machine a benchmark ran on, for the benchmark pages (no optional imports here)."""

from __future__ import annotations

import os
import platform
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
