"""The machine a demo ran on, for its report (and the benchmarks' tables)."""

from __future__ import annotations

import contextlib
import os
import platform
from pathlib import Path

import torch

from smartmocap import __version__


def cpu_name() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``), else what ``platform`` knows."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def machine_info(device: str = "cpu") -> dict[str, str]:
    """CPU, cores, OS, Python, torch and the fit's device, as text."""
    cpu = cpu_name()
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    info = {"cpu": cpu, "cores": f"{usable} usable of {os.cpu_count()}", "torch threads": str(torch.get_num_threads()),
            "os": platform.platform(), "python": platform.python_version(), "torch": torch.__version__,
            "smartmocap": __version__, "device": device}
    if os.environ.get("OMP_NUM_THREADS"):
        info["OMP_NUM_THREADS"] = os.environ["OMP_NUM_THREADS"]
    if device.startswith("cuda") and torch.cuda.is_available():
        info["device"] = f"{device} ({torch.cuda.get_device_name(torch.device(device))})"
    return info
