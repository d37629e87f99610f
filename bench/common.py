"""Shared bits of the benchmarks: the machine description every JSON result carries."""

from __future__ import annotations

import json
import os
import platform
import sys


def machine() -> dict:
    info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(), "python": sys.version.split()[0]}
    try:
        import torch

        info["torch"] = torch.__version__
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:
        pass
    try:
        import mujoco

        info["mujoco"] = mujoco.__version__
    except ImportError:
        pass
    return info


def emit(result: dict) -> None:
    print(json.dumps({**result, "machine": machine()}, indent=2))
