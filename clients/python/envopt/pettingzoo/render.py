"""Draws a world state as an RGB array with numpy only (no plotting library), and shows it in a
window for ``render_mode="human"`` (tkinter, from Python's standard library)."""

import time
from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import NoDisplay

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


class Window:
    """A window showing frames at up to ``fps`` per second. Opening it raises :class:`NoDisplay`
    when there is no display (or no tkinter), naming ``render_mode="rgb_array"``."""

    def __init__(self, title: str, fps: float) -> None:
        try:
            import tkinter
        except ImportError as e:
            raise NoDisplay(
                f'render_mode="human" needs tkinter, which this Python lacks ({e}); use render_mode="rgb_array" and show or save the frames yourself'
            ) from None
        self._tk = tkinter
        try:
            self._root = tkinter.Tk()
        except tkinter.TclError as e:
            raise NoDisplay(
                f'render_mode="human" needs a display, and none could be opened ({e}); use render_mode="rgb_array" and show or save the frames yourself'
            ) from None
        self._root.title(title)
        self._root.protocol("WM_DELETE_WINDOW", self.close)  # closed by its user
        self._label = tkinter.Label(self._root)
        self._label.pack()
        self._period = 1.0 / fps
        self._last = 0.0
        self._photo = None

    def show(self, img: np.ndarray) -> None:
        """Shows an RGB ``uint8`` [h, w, 3] frame, waiting out the rest of the frame period."""
        if self._root is None:
            return  # its user closed it: the episode goes on without a window
        h, w, _ = img.shape
        ppm = b"P6 %d %d 255\n" % (w, h) + np.ascontiguousarray(img, np.uint8).tobytes()
        wait = self._last + self._period - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        # master: each window is its own Tk; the label needs a live reference to its image.
        self._photo = self._tk.PhotoImage(master=self._root, data=ppm, format="PPM")
        self._label.configure(image=self._photo)
        self._root.update()
        self._last = time.monotonic()

    def close(self) -> None:
        if self._root is not None:
            root, self._root = self._root, None
            root.destroy()
