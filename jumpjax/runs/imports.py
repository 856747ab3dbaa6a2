"""Imports that leave out another package's optional extras, which cost seconds on a GPU image.

tensorboardX imports torch whenever torch is installed (about 10 s on the GPU image, which has
torch), and trimesh, which ``mujoco.mjx`` imports for mesh collisions, imports networkx (about 1 s
there). jumpjax uses neither extra: tensorboardX only to write scalars, and trimesh only through
MJX's convex hulls, which CI runs without networkx installed.
"""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def without(*names: str):
    """Inside the block, ``import name`` raises ImportError for each of ``names`` (what an optional
    import takes as "not installed"), unless the process has already imported it. Afterwards the
    packages import as before."""
    blocked = [n for n in names if n not in sys.modules]
    for name in blocked:
        sys.modules[name] = None  # the import system's "not importable" marker
    try:
        yield
    finally:
        for name in blocked:
            if name in sys.modules and sys.modules[name] is None:
                del sys.modules[name]
