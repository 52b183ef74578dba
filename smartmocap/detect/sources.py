"""Frames of one camera: a video file or a folder of images.

``find_sources(folder)``: every video file (the stem is the camera name) and every sub-folder
holding images (the folder name is the camera name), sorted by name. A source knows its image
size, its frame count and, for a video, its frame rate, and yields ``(frame index, BGR image)``
for a range of frames with a stride.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from smartmocap.errors import InputError

VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm", ".mpg", ".mpeg", ".wmv"}
IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp"}


@dataclass
class FrameSource:
    """One camera's frames."""

    name: str
    path: Path
    kind: str
    """``"video"`` or ``"images"``."""
    image_size: tuple[int, int]
    """(width, height) of the frames."""
    num_frames: int
    """Frame count (a video's own count, which some containers only estimate)."""
    fps: float | None
    """A video's frame rate; None for images."""
    files: list[Path] | None = None
    """The image files in order (images only)."""

    def frames(self, start: int = 0, stop: int | None = None, every: int = 1) -> Iterator[tuple[int, np.ndarray]]:
        """``(index, image)`` for indices ``start, start + every, ... < stop`` (None: to the end)."""
        if self.kind == "images":
            for i in range(start, len(self.files) if stop is None else min(stop, len(self.files)), every):
                img = cv2.imread(str(self.files[i]), cv2.IMREAD_COLOR)
                if img is None:
                    raise InputError(self.files[i], "cannot read this image")
                yield i, img
            return
        cap = cv2.VideoCapture(str(self.path))
        try:
            i = 0
            while stop is None or i < stop:
                if i < start or (i - start) % every:
                    if not cap.grab():
                        break
                    i += 1
                    continue
                ok, img = cap.read()
                if not ok:
                    break
                yield i, img
                i += 1
        finally:
            cap.release()


def open_video(path: str | Path) -> FrameSource:
    path = Path(path)
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise InputError(path, "cannot open this video (OpenCV could not decode it)")
        ok, img = cap.read()
        if not ok or img is None:
            raise InputError(path, "the video has no readable frame")
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    finally:
        cap.release()
    return FrameSource(name=path.stem, path=path, kind="video", image_size=(int(img.shape[1]), int(img.shape[0])),
                       num_frames=n, fps=fps if np.isfinite(fps) and fps > 0 else None)


def open_image_folder(folder: str | Path) -> FrameSource:
    folder = Path(folder)
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise InputError(folder, "no images in this folder")
    img = cv2.imread(str(files[0]), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(files[0], "cannot read this image")
    return FrameSource(name=folder.name, path=folder, kind="images", image_size=(int(img.shape[1]), int(img.shape[0])),
                       num_frames=len(files), fps=None, files=files)


def find_sources(folder: str | Path) -> list[FrameSource]:
    """The cameras of ``folder``: its videos and its sub-folders of images, sorted by camera name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "input folder does not exist")
    out: dict[str, FrameSource] = {}
    for p in sorted(folder.iterdir()):
        if p.name.startswith("."):
            continue
        src = None
        if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES:
            src = open_video(p)
        elif p.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir() if q.is_file()):
            src = open_image_folder(p)
        if src is None:
            continue
        if src.name in out:
            raise InputError(p, f"camera name {src.name!r} is used twice (by {out[src.name].path.name} too)")
        out[src.name] = src
    if not out:
        raise InputError(folder, f"no videos ({', '.join(sorted(VIDEO_SUFFIXES))}) or image folders found")
    return list(out.values())
