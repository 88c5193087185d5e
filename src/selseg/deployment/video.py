"""Frames in and out of video files with PyAV (FFmpeg's libraries): a video file or a folder of
frames (a frame sequence) read as uint8 RGB arrays, and an H.264 MP4 written from them."""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from selseg.data.errors import DatasetError
from selseg.limits import oversize
from selseg.data.image_io import list_images, read_rgb

VIDEO_EXTENSIONS = (".mp4", ".m4v", ".mov", ".avi", ".mkv", ".webm", ".mpg", ".mpeg")


def is_video(path: str | Path) -> bool:
    return Path(path).suffix.lower() in VIDEO_EXTENSIONS


def natural_key(path: Path) -> list:
    """``frame_2`` before ``frame_10``: digit runs compared as numbers."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", path.name)]


@dataclass
class FrameSource:
    """A video file or a folder of frames: ``frames()`` yields uint8 RGB [H, W, 3] in order;
    ``fps`` is the rate it was opened with, else the file's own (a folder's: 10); ``count`` the
    number of frames (None where the container does not say)."""

    path: Path
    fps: float
    count: int | None
    _files: list[Path] | None = field(default=None, repr=False)

    @classmethod
    def open(cls, path: str | Path, *, fps: float | None = None) -> "FrameSource":
        path = Path(path)
        if path.is_dir():
            files = sorted(list_images(path, recursive=False), key=natural_key)
            if not files:
                raise DatasetError(f"{path}: no frames (images) in this folder")
            return cls(path, float(fps or 10.0), len(files), files)
        if not path.is_file():
            raise DatasetError(f"{path}: no such video file or frame folder")
        av = _av()
        try:
            with av.open(str(path)) as container:
                if not container.streams.video:
                    raise DatasetError(f"{path}: holds no video stream")
                stream = container.streams.video[0]
                rate = stream.average_rate or stream.guessed_rate
                count = stream.frames or None
                problem = oversize(int(stream.codec_context.height or 0), int(stream.codec_context.width or 0))
                if problem is not None:
                    raise DatasetError(f"{path}: its frames are too large to decode: {problem}")
        except av.FFmpegError as err:
            raise DatasetError(f"{path}: not a readable video ({err.strerror or err})") from None
        return cls(path, float(fps or (rate if rate else 10.0)), count)

    def frame_name(self, index: int) -> str:
        """Frame ``index`` as a message names it: its file in a folder, else ``VIDEO frame N``."""
        return str(self._files[index]) if self._files is not None else f"{self.path} frame {index}"

    def frames(self) -> Iterator[np.ndarray]:
        if self._files is not None:
            for f in self._files:
                yield read_rgb(f)
            return
        av = _av()
        try:
            with av.open(str(self.path)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                for frame in container.decode(stream):
                    yield frame.to_ndarray(format="rgb24")
        except av.FFmpegError as err:
            raise DatasetError(f"{self.path}: the video could not be decoded ({err.strerror or err})") from None


class VideoWriter:
    """An H.264 (libx264, yuv420p) MP4 at ``fps``, written frame by frame (the file is created at
    the first frame: no frames, no file); frames of odd width or height get one black column /
    row (yuv420p needs even sizes). Use as a context manager."""

    def __init__(self, path: str | Path, fps: float, *, crf: int = 20) -> None:
        self.path, self.fps, self.crf = Path(path), fps, crf
        self._container = self._stream = None
        self._size: tuple[int, int] | None = None
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        av = _av()
        h, w = frame.shape[:2]
        even = (h + h % 2, w + w % 2)
        if self._size is None:
            self._size = even
            self._container = av.open(str(self.path), mode="w", format="mp4")
            self._stream = self._container.add_stream("libx264", rate=Fraction(self.fps).limit_denominator(1001))
            self._stream.pix_fmt = "yuv420p"
            self._stream.options = {"crf": str(self.crf)}
            self._stream.height, self._stream.width = even
        elif even != self._size:
            raise ValueError(f"{self.path}: frame {self.frames} is {h}x{w}, the video's frames are "
                             f"{self._size[0]}x{self._size[1]}")
        if (h, w) != even:
            padded = np.zeros((*even, 3), dtype=np.uint8)
            padded[:h, :w] = frame
            frame = padded
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._container is not None:
            for packet in self._stream.encode():  # flush the encoder
                self._container.mux(packet)
            self._container.close()
            self._container = None

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _av():
    try:
        import av
    except ImportError:  # a dependency; an environment that dropped it gets told what to install
        raise DatasetError("video needs PyAV: pip install av") from None
    return av
