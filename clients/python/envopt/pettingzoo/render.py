"""Draws a world state as an RGB array with numpy only (no plotting library)."""

from collections.abc import Iterable, Sequence

import numpy as np

COLORS = {"background": (250, 250, 250), "obstacle": (120, 120, 130), "agent": (200, 60, 50), "goal": (40, 150, 60), "trail": (240, 170, 60)}


def draw(bounds: Sequence[float], agents: np.ndarray, obstacles: np.ndarray, trails: Iterable[np.ndarray] = (), size: int = 400) -> np.ndarray:
    """``agents`` [n, 7] (x, y, vx, vy, r, gx, gy), ``obstacles`` [m, 6] (x, y, vx, vy, hw, hh)."""
    x0, y0, x1, y1 = bounds
    scale = size / max(x1 - x0, y1 - y0)
    h, w = int(round((y1 - y0) * scale)), int(round((x1 - x0) * scale))
    img = np.empty((h, w, 3), np.uint8)
    img[:] = COLORS["background"]
    ys, xs = np.mgrid[0:h, 0:w]
    px = x0 + (xs + 0.5) / scale
    py = y1 - (ys + 0.5) / scale

    def disc(cx, cy, r, color):
        img[(px - cx) ** 2 + (py - cy) ** 2 <= r * r] = color

    for o in obstacles:
        img[(np.abs(px - o[0]) <= o[4]) & (np.abs(py - o[1]) <= o[5])] = COLORS["obstacle"]
    for trail in trails:
        for p in trail:
            disc(p[0], p[1], 0.04, COLORS["trail"])
    for a in agents:
        g = 0.6 * a[4]
        img[(np.abs(px - a[5]) <= g) & (np.abs(py - a[6]) <= g)] = COLORS["goal"]
        disc(a[0], a[1], a[4], COLORS["agent"])
    return img
