"""Draws a world state as an RGB array with numpy only (no plotting library), and shows it in a
window for ``render_mode="human"`` (tkinter, from Python's standard library)."""

import time
from collections.abc import Iterable, Sequence

import numpy as np

from ..errors import NoDisplay

COLORS = {"background": (250, 250, 250), "obstacle": (120, 120, 130), "agent": (200, 60, 50), "goal": (40, 150, 60), "trail": (240, 170, 60)}


# Points of each agent's trail that are drawn (the latest): drawing stays the same cost however
# long the episode runs.
TRAIL = 200


def draw(bounds: Sequence[float], agents: np.ndarray, obstacles: np.ndarray, trails: Iterable[np.ndarray] = (), size: int = 400) -> np.ndarray:
    """``agents`` [n, 7] (x, y, vx, vy, r, gx, gy), ``obstacles`` [m, 6] (x, y, vx, vy, hw, hh).
    A pixel takes a shape's colour when its centre lies in the shape; each shape touches only
    the pixels of its bounding box."""
    x0, y0, x1, y1 = bounds
    scale = size / max(x1 - x0, y1 - y0)
    h, w = int(round((y1 - y0) * scale)), int(round((x1 - x0) * scale))
    img = np.empty((h, w, 3), np.uint8)
    img[:] = COLORS["background"]

    def span(lo: float, hi: float, n: int) -> tuple[int, int]:
        """The pixels (of n) whose centres, at (i + 0.5) / scale, lie in [lo, hi] (in pixels)."""
        return max(int(np.ceil(lo - 0.5)), 0), min(int(np.floor(hi - 0.5)) + 1, n)

    def window(cx: float, cy: float, hx: float, hy: float) -> tuple[int, int, int, int] | None:
        c0, c1 = span((cx - hx - x0) * scale, (cx + hx - x0) * scale, w)
        r0, r1 = span((y1 - cy - hy) * scale, (y1 - cy + hy) * scale, h)
        return (r0, r1, c0, c1) if c0 < c1 and r0 < r1 else None

    def box(cx: float, cy: float, hx: float, hy: float, color: tuple[int, int, int]) -> None:
        if (win := window(cx, cy, hx, hy)) is not None:
            r0, r1, c0, c1 = win
            img[r0:r1, c0:c1] = color

    def disc(cx: float, cy: float, r: float, color: tuple[int, int, int]) -> None:
        if (win := window(cx, cy, r, r)) is not None:
            r0, r1, c0, c1 = win
            px = x0 + (np.arange(c0, c1) + 0.5) / scale
            py = y1 - (np.arange(r0, r1) + 0.5) / scale
            img[r0:r1, c0:c1][(px[None, :] - cx) ** 2 + (py[:, None] - cy) ** 2 <= r * r] = color

    for o in obstacles:
        box(o[0], o[1], o[4], o[5], COLORS["obstacle"])
    for trail in trails:
        for p in trail[-TRAIL:]:
            disc(p[0], p[1], 0.04, COLORS["trail"])
    for a in agents:
        box(a[5], a[6], 0.6 * a[4], 0.6 * a[4], COLORS["goal"])
        disc(a[0], a[1], a[4], COLORS["agent"])
    return img


def present(window: "Window | None", frame: np.ndarray) -> np.ndarray | None:
    """What ``render()`` returns: the frame (``rgb_array``), or ``None`` once it is shown in the
    window (``human``)."""
    if window is None:
        return frame
    window.show(frame)
    return None


def close(window: "Window | None") -> None:
    if window is not None:
        window.close()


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
