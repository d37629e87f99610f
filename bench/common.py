"""Shared bits of the benchmarks: the machine description every JSON result carries, and evaluations kept
per case so that a re-run reads them."""

from __future__ import annotations

import json
import os
import platform
import sys
from pathlib import Path


def cpu_model() -> str | None:
    """The CPU's model name and its vector extensions (Linux): VMs of one kind differ here, and so do
    the rates (AVX-512 and AMX speed torch's kernels several times over)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    fields = {k.strip(): v.strip() for k, v in (line.split(":", 1) for line in text.splitlines() if ":" in line)}
    name = fields.get("model name") or None
    flags = set(fields.get("flags", "").split())
    vector = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_tile") if f in flags]
    return f"{name} ({', '.join(vector) or 'no AVX2'})" if name else None


def machine() -> dict:
    info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu": cpu_model(), "cpu_count": os.cpu_count(), "python": sys.version.split()[0]}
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


def evaluated(bench: str, policy: str, flags: list[str], out: Path) -> dict:
    """The first entry of `out`/report.json: `evaluate.py POLICY FLAGS --out OUT` is run unless that report
    exists (a case already flown is read, not re-run); a failed evaluation ends the bench, naming it."""
    from swarm_mj import eval_cli  # the env and torch: only for the benches that evaluate

    if not (out / "report.json").is_file():
        argv = [policy, *flags, "--out", str(out), "--no-progress"]
        if eval_cli.main(argv) != 0:
            raise SystemExit(f"{bench}: evaluate.py {' '.join(argv)} failed")
    return json.loads((out / "report.json").read_text())["results"][0]
