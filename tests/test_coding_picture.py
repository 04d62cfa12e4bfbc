"""The coding page's picture: zoom, the JA sheet's pages, and the recorded JPEG sent as it is."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from coding.picture import CHROME_HEIGHT, TILE_MIN_WIDTH, SheetLayout, picture_width, show, zoomed
from coding.workstation import Workstation
from pipelines.annotation.codes import load_scheme
from pipelines.messages import CameraIntrinsics, ColorFrame, DepthFrame
from pipelines.session import SessionMetadata, SessionWriter

from .coding_helpers import JA_FRAME, coding_session
from .synthetic import T0_NS, frame_times


@given(
    st.integers(4, 64),
    st.integers(4, 64),
    st.sampled_from([1.0, 1.5, 2.0, 3.0, 4.0]),
    st.floats(0, 1),
    st.floats(0, 1),
)
def test_a_zoom_shows_its_share_of_the_frame_and_never_leaves_it(
    h: int, w: int, zoom: float, cx: float, cy: float
) -> None:
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([yy, xx, np.zeros_like(xx)], -1).astype(np.uint8)  # each pixel says where it is
    out = zoomed(img, zoom, (cx, cy))
    assert out.shape[:2] == (max(1, round(h / zoom)), max(1, round(w / zoom)))
    y0, x0 = int(out[0, 0, 0]), int(out[0, 0, 1])
    assert np.array_equal(out, img[y0 : y0 + out.shape[0], x0 : x0 + out.shape[1]])  # a crop, inside the frame
    if zoom > 1:  # centred on the point where the frame's edges allow
        want_x = min(max(cx * w - out.shape[1] / 2, 0), w - out.shape[1])
        assert abs(x0 - want_x) <= 1


@given(st.integers(0, 4000), st.integers(0, 2500), st.sampled_from([0.75, 0.5625, 1.0]))
def test_a_sheet_page_fits_the_picture_at_a_size_a_coder_can_judge(window_w: int, window_h: int, aspect: float) -> None:
    width = picture_width(window_w)
    lay = SheetLayout.fit(width, window_h, aspect)
    assert lay.columns * lay.tile_width <= width
    assert lay.columns >= 2 and lay.rows >= 1
    if width >= 2 * TILE_MIN_WIDTH:
        assert lay.tile_width >= TILE_MIN_WIDTH or lay.tile_width == 640
    if lay.rows > 1:  # more than one row only where they fit the window's height
        assert lay.rows * lay.tile_width * aspect <= max(window_h, 2 * CHROME_HEIGHT) - CHROME_HEIGHT


def test_the_sheet_pages_hold_every_frame_of_the_window_in_order(tmp_path: Path) -> None:
    ws = Workstation(coding_session(tmp_path / "p.mcap"), "ann", load_scheme())
    try:
        cue = ws.timeline.ja_cues[0]
        first, last = ws.timeline.window(cue)
        assert (first, last) == (JA_FRAME - 45, JA_FRAME - 1)
        lay = SheetLayout(3, 2, 96)
        pages = ws.window_pages(cue, lay.per_page)
        assert pages == 8  # 45 frames, 6 a page
        tile_h = round(ws.image(0).shape[0] * 96 / ws.image(0).shape[1])
        shown = 0
        for page in range(pages):
            sheet = ws.window_sheet(cue, page, lay.columns, lay.rows, lay.tile_width)
            assert sheet.shape[1] == 3 * 96 and sheet.shape[0] % tile_h == 0
            tiles = [sheet[r * tile_h : (r + 1) * tile_h, c * 96 : (c + 1) * 96] for r in range(2) for c in range(3)]
            shown += sum(t.any() for t in tiles)
        assert shown == last - first + 1  # every frame once, the last page's spare tiles left black
    finally:
        ws.close()


def test_the_recorded_jpeg_is_what_the_page_is_sent(tmp_path: Path) -> None:
    k = CameraIntrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    meta = SessionMetadata(participant_id="P01", protocol="t", condition="JA", start_time_ns=T0_NS)
    path = tmp_path / "jpeg.mcap"
    rng = np.random.default_rng(0)
    with SessionWriter(path, meta, jpeg_quality=90) as w:
        for t in frame_times(3):
            w.write(DepthFrame(t, np.full((48, 64), 2000, np.uint16), k), block=True)
            w.write(ColorFrame(t, rng.integers(0, 255, (48, 64, 3), dtype=np.uint8), k), block=True)
    ws = Workstation(path, "ann", load_scheme())
    try:
        recorded = ws.jpeg(1)
        assert recorded is not None and recorded[0][:2] == b"\xff\xd8" and recorded[1] == (48, 64, 3)
        msg = ws.session.stream(ws.timeline.ref.frame_topic)[1]
        assert recorded[0] == msg.image  # the bytes as written, not re-encoded
    finally:
        ws.close()


class _Handle:
    def __init__(self) -> None:
        self.image: np.ndarray | None = None
        self._data: bytes | None = None


@pytest.mark.parametrize("picture", [b"\xff\xd8jpeg", np.zeros((2, 2, 3), np.uint8)])
def test_show_hands_bytes_on_as_they_are_and_arrays_to_be_encoded(picture: np.ndarray | bytes) -> None:
    h = _Handle()
    show(h, picture)
    if isinstance(picture, bytes):
        assert h._data == picture and h.image is None
    else:
        assert h.image is picture and h._data is None
