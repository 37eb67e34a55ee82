"""Hand-built neighbour tables for unit tests of the core (B = 1 robot, K neighbours, M targets)."""

from __future__ import annotations

import numpy as np

from swarmctl.core.state import NO_TARGET, Inbox, SearchMode, StateMessage


def inbox(
    positions,
    m: int = 1,
    modes=None,
    targets=None,
    intensities=None,
    ids=None,
    captured=None,
    estimates=None,
    best=None,
) -> Inbox:
    k = len(positions)
    pos = np.array(positions, float).reshape(1, k, 2)
    modes = np.array(modes if modes is not None else [SearchMode.ROAMING] * k, np.int64).reshape(1, k)
    targets = np.array(targets if targets is not None else [NO_TARGET] * k, np.int64).reshape(1, k)
    inten = np.full((1, k, m), np.nan) if intensities is None else np.array(intensities, float).reshape(1, k, m)
    ids = np.array(ids if ids is not None else range(100, 100 + k), np.int64).reshape(1, k)
    cap = np.zeros((1, k, m), bool) if captured is None else np.array(captured, bool).reshape(1, k, m)
    est = np.full((1, k, m, 2), np.nan) if estimates is None else np.array(estimates, float).reshape(1, k, m, 2)
    if best is None:
        best_i, best_p = inten.copy(), np.repeat(pos[:, :, None, :], m, axis=2)
    else:
        best_i = np.array([b[0] for b in best], float).reshape(1, k, m)
        best_p = np.array([b[1] for b in best], float).reshape(1, k, m, 2)
    msg = StateMessage(
        robot_id=ids,
        pos_m=pos,
        vel_mps=np.zeros_like(pos),
        pos_next_m=pos.copy(),
        mode=modes,
        target=targets,
        intensity=inten,
        best_pos_m=best_p,
        best_intensity=best_i,
        estimate_m=est,
        estimate_step=np.zeros((1, k, m), np.int64),
        captured=cap,
        swept=np.zeros((1, k, 0), np.uint8),
        sensed=np.ones((1, k), bool),
    )
    return Inbox(valid=np.ones((1, k), bool), msg=msg)


def count_calls(monkeypatch, module, name: str) -> list[int]:
    """Replace module.name by a spy that still calls it; the list gets one entry per call (so a test
    comparing a compiled path with numpy can check the kernel ran, and is never numpy against numpy)."""
    calls: list[int] = []
    real = getattr(module, name)

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, spy)
    return calls
