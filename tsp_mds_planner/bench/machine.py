"""The machine a benchmark ran on: CPU, cores, library versions, git revision, load."""

from __future__ import annotations

import os
from pathlib import Path
import platform
import subprocess
from typing import Any

__all__ = ['load_average', 'machine_info']


def machine_info() -> dict[str, Any]:
    """CPU model, core count, Python and library versions, git revision."""
    model = platform.processor() or 'unknown'
    try:
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                model = line.split(':', 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {'cpu': model, 'cores': os.cpu_count(),
                            'python': platform.python_version(),
                            'platform': platform.platform(), 'git': _git_revision()}
    for mod in ('numpy', 'scipy', 'shapely', 'numba', 'elkai', 'ortools'):
        try:
            info[mod] = __import__(mod).__version__
        except (ImportError, AttributeError):
            info[mod] = None
    return info


def _git_revision() -> str | None:
    """Commit of the source tree (with ``+dirty`` for local changes), None outside git."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], cwd=root, text=True,
                              capture_output=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(['git', 'status', '--porcelain', '--untracked-files=no'],
                               cwd=root, text=True, capture_output=True, timeout=10).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ('+dirty' if dirty.strip() else '')


def load_average() -> float | None:
    """1-minute load average of the machine (None where the OS has none)."""
    try:
        return float(os.getloadavg()[0])
    except (AttributeError, OSError):
        return None
