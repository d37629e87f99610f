"""Headless OpenGL contexts made safe for the Python libraries that bundle an LLVM of their own.

Mesa's software renderer (llvmpipe, what EGL and OSMesa give on a machine without a GPU) loads
libLLVM with its symbols global. triton's libtriton.so links a different LLVM statically and exports
its symbols; loaded after Mesa's, its static initialisers bind to Mesa's copy and the process dies
with a segmentation fault. torch.optim imports torch._dynamo, which imports triton, so with the CUDA
torch wheel pip installs by default, any learner built after the cameras' first frame crashed.
Loading triton first is enough: each library then resolves its own LLVM. Importing dm_control.mjcf
already opens an EGL display (dm_control's renderer does at import), so swarm_mj.sim loads them
before anything else it imports, and every GL context made here checks again.
"""

from __future__ import annotations

import functools
import importlib.util

import mujoco

# Libraries that carry their own LLVM and must be loaded before Mesa's.
LLVM_BUNDLERS = ("triton",)


@functools.cache
def load_llvm_bundlers() -> tuple[str, ...]:
    """Import each installed LLVM-bundling library once; returns the ones loaded. Cheap (~0.1 s)."""
    loaded = []
    for name in LLVM_BUNDLERS:
        if importlib.util.find_spec(name) is None:
            continue
        importlib.import_module(name)
        loaded.append(name)
    return tuple(loaded)


def gl_context(width: int, height: int) -> mujoco.GLContext:
    """A current off-screen GL context of the MUJOCO_GL backend, made after load_llvm_bundlers()."""
    load_llvm_bundlers()
    context = mujoco.GLContext(width, height)
    context.make_current()
    return context


def renderer(model: mujoco.MjModel, height: int, width: int, **kwargs) -> mujoco.Renderer:
    """mujoco.Renderer (which makes its own GL context), made after load_llvm_bundlers()."""
    load_llvm_bundlers()
    return mujoco.Renderer(model, height, width, **kwargs)
