"""Frames as they come, for streaming prediction: a video file, a folder of images, or a camera (OpenCV).

:func:`open_stream` gives a :class:`FrameStream`, an iterator of :class:`StreamFrame` (the source's frame index,
(H, W, 3) uint8 RGB, and how many source frames were dropped just before it). Nothing is decoded ahead, nothing
is cached on disk: one frame is in memory at a time.

A *live* stream (a camera; or a file with ``live=True``, paced at its own fps as a camera would deliver it) is read
by a thread that keeps only the newest frame: frames that arrive while the consumer is busy are dropped and
counted, so the consumer always gets the present.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ego_lightning.data.errors import DataFormatError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass
class StreamFrame:
    index: int            # the source's frame number (0-based)
    image: np.ndarray     # (H, W, 3) uint8 RGB
    dropped_before: int   # source frames dropped between the previous delivered frame and this one (live only)


class FrameStream:
    """One source's frames in order. ``kind``: ``video`` | ``folder`` | ``camera``; ``size``: (W, H);
    ``fps``: the source's rate (a folder: ``fps`` given, default 30); ``expected``: the frame count the source
    declares (None for a camera); ``live``; after iterating, ``delivered`` and ``dropped``."""

    def __init__(self, source: str, kind: str, fps: float, size: tuple[int, int], expected: int | None,
                 live: bool, frames: Iterator[tuple[int, np.ndarray]], closer=None):
        self.source, self.kind, self.fps, self.size = source, kind, float(fps), size
        self.expected, self.live = expected, bool(live)
        self.delivered = self.dropped = 0
        self._frames, self._close = frames, closer

    def __iter__(self) -> Iterator[StreamFrame]:
        last = -1
        for index, img in self._frames:
            gap = index - last - 1
            last = index
            self.delivered += 1
            self.dropped += gap
            yield StreamFrame(index, img, gap)

    def close(self) -> None:
        if self._close is not None:
            self._close()
            self._close = None

    def truncated(self) -> str | None:
        """After a whole video file is read: why it looks truncated (fewer frames decoded than its header says),
        or None."""
        if self.kind != "video" or not self.expected:
            return None
        seen = self.delivered + self.dropped
        if seen < self.expected - 1:  # containers may count one frame more than they hold
            return f"decodes to {seen} frames but its header says {self.expected}: truncated or corrupt"
        return None


def _rgb(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _folder_stream(root: Path, fps: float) -> FrameStream:
    files = sorted(p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise DataFormatError(root, f"a frame folder with no images ({', '.join(IMAGE_SUFFIXES)})")
    first = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
    if first is None:
        raise DataFormatError(files[0], "image does not decode")
    size = (first.shape[1], first.shape[0])

    def frames():
        for i, p in enumerate(files):
            img = first if i == 0 else cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise DataFormatError(p, "image does not decode")
            if (img.shape[1], img.shape[0]) != size:
                raise DataFormatError(p, f"is {img.shape[1]}x{img.shape[0]} but {files[0].name} is "
                                         f"{size[0]}x{size[1]}: every image of a frame folder must have one size")
            yield i, _rgb(img)

    return FrameStream(str(root), "folder", fps, size, len(files), False, frames())


class _LatestFrame:
    """A reader thread that keeps only the newest frame of a capture (a camera delivers whether or not we read)."""

    def __init__(self, cap: cv2.VideoCapture, pace_fps: float | None):
        self.cap, self.pace = cap, pace_fps
        self.cond = threading.Condition()
        self.latest: tuple[int, np.ndarray] | None = None
        self.done = False
        self.error: BaseException | None = None
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        t0, n = time.perf_counter(), 0
        try:
            while not self.stop:
                ok, bgr = self.cap.read()
                if not ok:
                    break
                if self.pace:
                    wait = t0 + n / self.pace - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)
                with self.cond:
                    self.latest = (n, bgr)
                    self.cond.notify_all()
                n += 1
        except BaseException as e:  # noqa: BLE001 - handed to the consumer
            self.error = e
        finally:
            with self.cond:
                self.done = True
                self.cond.notify_all()

    def frames(self) -> Iterator[tuple[int, np.ndarray]]:
        taken = -1
        while True:
            with self.cond:
                while not self.done and (self.latest is None or self.latest[0] == taken):
                    self.cond.wait()
                if self.latest is None or self.latest[0] == taken:
                    break
                taken, bgr = self.latest
            yield taken, _rgb(bgr)
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        self.stop = True
        self.thread.join(timeout=2.0)
        self.cap.release()


def _capture_stream(source: str, cap: cv2.VideoCapture, kind: str, live: bool) -> FrameStream:
    fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0) or 30.0
    expected = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) if kind == "video" else None
    ok, bgr = cap.read()
    if not ok:
        cap.release()
        raise DataFormatError(source, "the video decodes to zero frames (empty or corrupt)" if kind == "video"
                              else "the camera gives no frame")
    size = (bgr.shape[1], bgr.shape[0])
    if live:
        if kind == "video":  # from its first frame again, delivered at its own rate
            cap.release()
            cap = cv2.VideoCapture(source)
        reader = _LatestFrame(cap, fps if kind == "video" else None)
        return FrameStream(source, kind, fps, size, expected, True, reader.frames(), reader.close)

    def frames():
        yield 0, _rgb(bgr)
        n = 1
        while True:
            ok, img = cap.read()
            if not ok:
                break
            yield n, _rgb(img)
            n += 1

    return FrameStream(source, kind, fps, size, expected, False, frames(), cap.release)


def open_stream(source: str | int | Path, live: bool | None = None, fps: float | None = None) -> FrameStream:
    """A :class:`FrameStream` for ``source``: a camera index (an int, or a string of digits), a video file, or a
    folder of images (sorted by name, all of one size). ``live``: None = a camera is live, files are read whole;
    True = frames arriving while the consumer is busy are dropped (a file is then paced at its fps).
    ``fps``: a folder's frame rate (default 30). Raises :class:`DataFormatError` naming the file."""
    text = str(source)
    if isinstance(source, int) or text.isdigit():
        cap = cv2.VideoCapture(int(text))
        if not cap.isOpened():
            raise DataFormatError(f"camera {text}", "does not open (no such camera, or it is busy)")
        return _capture_stream(f"camera {text}", cap, "camera", True if live is None else bool(live))
    path = Path(text).expanduser()
    if path.is_dir():
        if live:
            raise DataFormatError(path, "live=true is for a camera or a video file, not a frame folder")
        return _folder_stream(path, float(fps or 30.0))
    if not path.exists():
        raise DataFormatError(path, "input does not exist (give a video file, a folder of images or a camera index)")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise DataFormatError(path, "one image is not a stream: give a video file, a folder of images or a camera")
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DataFormatError(path, "not a video OpenCV can open (an unknown codec, a truncated or corrupt file; "
                                    "nor a folder of images, nor a camera index)")
    return _capture_stream(str(path), cap, "video", bool(live))


__all__ = ["FrameStream", "StreamFrame", "open_stream", "IMAGE_SUFFIXES"]
