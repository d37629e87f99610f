"""Processes a test starts: whatever it leaves running is killed with everything it started."""

import subprocess

import psutil


def kill_tree(proc: subprocess.Popen) -> None:
    """The process and everything it started (Ray's head processes and workers)."""
    try:
        parent = psutil.Process(proc.pid)
        family = [*parent.children(recursive=True), parent]
    except psutil.NoSuchProcess:
        return
    for p in family:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(family, timeout=30)
