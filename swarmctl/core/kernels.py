"""The numba kernels' modules (swarmctl.core.*_jit), for the stages' compiled paths.

Each is imported at its first compiled call, never before, so that a robot process (which runs the
numpy paths) never loads numba; and then kept, because an import statement costs 1-2 us and ran at
every stage of every step. Callers name the module
(`kernel("hearing_jit").hear_rows(...)`) and look the function up on it at each call, so that a test
can swap a kernel function on its module.
"""

from __future__ import annotations

import functools
import importlib
from types import ModuleType


@functools.cache
def kernel(name: str) -> ModuleType:
    """swarmctl.core.<name>, imported once."""
    if not name.endswith("_jit"):
        raise ValueError(f"{name!r} is not a kernel module")
    return importlib.import_module(f"{__package__}.{name}")
