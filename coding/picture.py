"""The coding page's picture: the frame, docked left and as large as the window allows, with zoom;
and the JA window's frames as pages of a contact sheet at a size a coder can judge.

viser shows an image at its own size at most; ``PICTURE_CSS`` lets it fill its panel's width
(the height capped to the window's, the aspect kept). A browser reports its window's size when it
connects (viser's camera message), before its page is built, so the picture panel is given what
the controls leave; the coder can drag the panel's edge to change it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

CONTROLS_WIDTH = 400  # the control panel at control_width="large"
PICTURE_WIDTH = 800  # where the browser's window size is not known
WINDOW_HEIGHT = 800
CHROME_HEIGHT = 170  # the panel's tab bar, the page buttons and the line above the sheet
TILE_MIN_WIDTH = 280  # a JA-sheet frame is shown at least this wide: which way a head is turned is visible
ZOOMS = (1.0, 1.5, 2.0, 3.0, 4.0)
PICTURE_CSS = (
    "<style>img[style*='max-width: 100%'] "
    "{ width: 100%; max-height: calc(100vh - 120px); object-fit: contain; }</style>"
)


def window_size(client: Any) -> tuple[int, int]:
    """The browser window's (width, height) in CSS pixels; (0, 0) where it has not said."""
    try:
        return int(client.camera.image_width), int(client.camera.image_height)
    except Exception:  # no camera message yet, or a browser that left
        return 0, 0


def picture_width(window_width: int) -> int:
    """The picture panel's width: what the window leaves beside the controls."""
    return max(480, window_width - CONTROLS_WIDTH) if window_width > 0 else PICTURE_WIDTH


@dataclass(frozen=True)
class SheetLayout:
    """A page of the JA sheet: ``columns`` x ``rows`` frames, each ``tile_width`` pixels wide."""

    columns: int
    rows: int
    tile_width: int

    @property
    def per_page(self) -> int:
        return self.columns * self.rows

    @classmethod
    def fit(cls, width: int, height: int, aspect: float = 0.75) -> SheetLayout:
        """The most frames that fit the picture panel (``width``) and the window (``height``) at
        ``TILE_MIN_WIDTH`` or more each (``aspect``: a frame's height / width); of equals, the larger."""
        room = max(height, 2 * CHROME_HEIGHT) - CHROME_HEIGHT
        best = cls(2, 1, min(width // 2, 640))
        for columns in range(2, max(2, width // TILE_MIN_WIDTH) + 1):
            tile = width // columns
            rows = max(1, int(room // (tile * aspect)))
            if columns * rows > best.per_page:
                best = cls(columns, rows, min(tile, 640))
        return best


def zoomed(img: np.ndarray, zoom: float, centre: tuple[float, float] = (0.5, 0.5)) -> np.ndarray:
    """The part of ``img`` a ``zoom`` shows around ``centre`` (fractions of its width and height),
    at the image's own pixels (the page scales it up); the crop stays inside the image."""
    if zoom <= 1.0:
        return img
    h, w = img.shape[:2]
    cw, ch = max(1, round(w / zoom)), max(1, round(h / zoom))
    x0 = int(np.clip(round(centre[0] * w - cw / 2), 0, w - cw))
    y0 = int(np.clip(round(centre[1] * h - ch / 2), 0, h - ch))
    return np.ascontiguousarray(img[y0 : y0 + ch, x0 : x0 + cw])


def show(handle: Any, picture: np.ndarray | bytes) -> None:
    """Hand viser a picture: an array (viser encodes it), or JPEG bytes as they are, which is what
    viser's image setter itself ends with (``GuiImageProps._data``, the handle made as JPEG)."""
    if isinstance(picture, bytes):
        handle._data = picture
    else:
        handle.image = picture
