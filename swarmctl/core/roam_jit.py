"""Spiral roaming (stages/steer.py `_roam`: the APF field of Eq. 3-5, Eq. 6, and the spiral of Eq. 2 in
spiral.py) compiled with numba, one robot at a time, for the batch engine.

The numpy code remains the definition; this repeats its arithmetic in its order
(tests/unit/test_roam_jit.py compares them exactly). The field's sums over the neighbours are numpy's
pairwise sums. A carrot's lag is `np.linalg.norm`'s sqrt(dx^2 + dy^2), not hypot. The spiral's cos
and sin are the C library's, as numpy's are on the machines this was checked on; the test compares
them bit for bit, so a platform where they differ fails the test rather than drifting silently.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

from swarmctl.protocol.state import SearchMode

from .jit_numpy import np_clip, np_hypot_many, np_max, np_sum
from .spiral import SKIP_DPHI, SKIP_STEPS

F64 = NDArray[np.float64]
I64 = NDArray[np.int64]

_ROAMING = int(SearchMode.ROAMING)


@numba.njit(cache=True)
def _inside(x: float, y: float, w: float, h: float) -> bool:
    return x >= 0.0 and x <= w and y >= 0.0 and y <= h


@numba.njit(cache=True)
def roam_rows(
    mode: I64, mode_before: I64, pos: F64, center0: F64, phi0: F64, start: F64, delta: F64, dist: F64,
    apf: bool, centre: bool, any_roam: bool, gm2: float, r1: float, r2: float, r3: float, k_att: float,
    vmax: float, dt: float, pitch: float, step_m: float, w: float, h: float, diag: float,
    cmd: F64, center: F64, phi: F64,
) -> None:  # fmt: skip
    """Fill cmd (B, 2), center (B, 2), phi (B,) as `_roam` returns them. start (B,): each robot's
    spiral start angle; delta, dist: hear's geometry (dist +inf where not heard; delta read only for APF
    roaming, and may be empty otherwise)."""
    b, k = dist.shape
    a = pitch / (2.0 * np.pi)
    fx_terms = np.empty(max(k, 1))
    fy_terms = np.empty(max(k, 1))
    # APF roaming: apf.roaming_force for every robot roaming, then the lengths apf.clamp_speed takes,
    # all at once (the port runs in SIMD lanes that way: 3.4 ns a length here, 13 ns one at a time)
    n_f = b if apf else 0
    uxs, uys, u_len = np.zeros(n_f), np.zeros(n_f), np.empty(n_f)
    for i in range(n_f):
        if mode[i] != _ROAMING:
            continue
        for j in range(k):
            r = dist[i, j]
            mag = 0.0
            if math.isfinite(r):
                rr = np_max(r, 1.0)
                f = 1.0 if r < r3 else (0.0 if r < r2 else (-k_att if r < r1 else 0.0))
                mag = gm2 / (rr * rr * rr) * f
            fx_terms[j] = delta[i, j, 0] * mag
            fy_terms[j] = delta[i, j, 1] * mag
        uxs[i], uys[i] = np_sum(fx_terms, 0, k), np_sum(fy_terms, 0, k)
    np_hypot_many(uxs, uys, u_len)
    for i in range(b):
        roam = mode[i] == _ROAMING
        restart0 = roam and mode_before[i] != _ROAMING
        cx, cy = (pos[i, 0], pos[i, 1]) if restart0 else (center0[i, 0], center0[i, 1])
        ph = 0.0 if restart0 else phi0[i]
        if not roam:  # every other robot keeps its spiral as it was
            if apf and centre and any_roam:  # (numpy clips every centre to the area when any robot roams)
                cx, cy = np_clip(cx, 0.0, w), np_clip(cy, 0.0, h)
            cmd[i, 0], cmd[i, 1] = 0.0, 0.0
            center[i, 0], center[i, 1], phi[i] = cx, cy, ph
            continue
        px, py = pos[i, 0], pos[i, 1]
        ux, uy = 0.0, 0.0  # the field's push
        if apf:  # apf.roaming_force (above), then apf.clamp_speed
            ux, uy, s = uxs[i], uys[i], u_len[i]
            scale = vmax / np_max(s, 1e-12) if s > vmax else 1.0
            ux, uy = ux * scale, uy * scale
            if centre:  # Eq. 6, our reading: the push displaces the spiral's centre
                cx, cy = np_clip(cx + ux * dt, 0.0, w), np_clip(cy + uy * dt, 0.0, h)
                ux, uy = 0.0, 0.0
        # spiral.advance: the carrot runs ahead by what the robot can still cover this step
        ang = start[i] + ph
        qx, qy = cx + a * ph * math.cos(ang), cy + a * ph * math.sin(ang)
        lx, ly = qx - px, qy - py
        lag = math.sqrt(lx * lx + ly * ly)
        ph = ph + np_max(step_m - lag, 0.0) / (a * math.sqrt(ph * ph + 1.0))
        ang = start[i] + ph
        cos_a, sin_a = math.cos(ang), math.sin(ang)  # kept for the carrot unless the angle changes again
        out = False
        if not _inside(cx + a * ph * cos_a, cy + a * ph * sin_a, w, h):
            out = True  # skip the arcs outside the area, at a fixed angular step
            for _ in range(SKIP_STEPS):
                ph = ph + SKIP_DPHI
                ang = start[i] + ph
                cos_a, sin_a = math.cos(ang), math.sin(ang)
                if _inside(cx + a * ph * cos_a, cy + a * ph * sin_a, w, h):
                    out = False
                    break
        if out or a * ph > diag:  # exhausted: restart at the robot
            cx, cy, ph = px, py, 0.0
            ang = start[i] + ph
            cos_a, sin_a = math.cos(ang), math.sin(ang)
        qx, qy = cx + a * ph * cos_a, cy + a * ph * sin_a
        cmd[i, 0], cmd[i, 1] = (qx - px) / dt + ux, (qy - py) / dt + uy
        center[i, 0], center[i, 1], phi[i] = cx, cy, ph
