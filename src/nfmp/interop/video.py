"""Video frames by PyAV (FFmpeg): one frame of a file by its time, and a file written frame by frame.

A LeRobot camera is a video file per chunk of episodes (v3: many episodes one after another; v2.1: one episode per
file); an importer wants one frame of each episode, the scene, so :class:`FrameReader` keeps the last file open and
seeks to the key frame before the wanted time instead of decoding the whole file. Nothing holds more than one
frame and the decoder's own buffers.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import numpy as np

from nfmp.errors import DatasetError, NfmpError
from nfmp.interop.common import require

CODECS = {"h264": "libx264", "av1": "libsvtav1"}
"""``--codec`` name -> FFmpeg encoder; LeRobot records AV1 by default and reads both."""
QUALITY = {"libx264": {"crf": "12", "preset": "medium"}, "libsvtav1": {"crf": "20", "preset": "8"}}
"""Encoder options: a scene is a still frame the model learns from, so the quality is high (the mean error of an
exported and re-imported peg-in-hole scene is 1.7 grey levels of 255 at these settings, most of it the 4:2:0
chroma, up to 74 at coloured edges; BENCHMARKS.md)."""
LOSSLESS = ("libx264rgb", "rgb24", {"qp": "0", "preset": "medium"})
"""Encoder, pixel format and options of lossless video: H.264 on the RGB planes at quantiser 0, so the frames come
back exactly (no YUV conversion), for players that decode the High 4:4:4 profile (FFmpeg, so PyAV and torchcodec;
not most browsers)."""


class FrameReader:
    """Frames of video files by time; keeps the last file opened (use it as a context manager).

    Args:
        extra: the nfmp extra that installs PyAV, named when it is missing.
    """

    def __init__(self, extra: str = "lerobot") -> None:
        self._av = require("av", extra)
        self._path: Path | None = None
        self._container = None

    def __enter__(self) -> FrameReader:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
        self._container, self._path = None, None

    def frame(self, path: str | os.PathLike, seconds: float, fps: float, where: str) -> np.ndarray:
        """The frame of ``path`` shown at ``seconds`` from the file's start (the first whose time is within half a
        frame of it, at ``fps``) as ``(H, W, 3)`` uint8; :class:`DatasetError` naming ``where`` (the episode) when the
        file is missing, unreadable or ends before that time."""
        path = Path(path)
        if path != self._path:
            self.close()
            if not path.is_file():
                raise DatasetError(path, f"{where}: video file does not exist")
            try:
                self._container = self._av.open(str(path))
            except self._av.FFmpegError as err:
                raise DatasetError(path, f"{where}: unreadable video ({err})") from None
            if not self._container.streams.video:
                raise DatasetError(path, f"{where}: has no video stream")
            self._path = path
        stream = self._container.streams.video[0]
        start = float(stream.start_time * stream.time_base) if stream.start_time is not None else 0.0
        tolerance = 0.5 / fps
        last = None
        try:
            self._container.seek(max(int((start + seconds) / stream.time_base), 0), stream=stream, backward=True)
            for frame in self._container.decode(stream):
                at = float(frame.time) - start
                if at >= seconds - tolerance:
                    return frame.to_ndarray(format="rgb24")
                last = at
        except self._av.FFmpegError as err:
            raise DatasetError(path, f"{where}: unreadable video ({err})") from None
        ends = "has no frames" if last is None else f"ends with a frame at {last:.3f} s"
        raise DatasetError(path, f"{where}: the video is shorter than its frame index says: it {ends}, the frame wanted is at {seconds:.3f} s")


class VideoWriter:
    """Writes ``(H, W, 3)`` uint8 frames at ``fps`` into one video file (H and W even: the 4:2:0 chroma of players
    and LeRobot halves them).

    Args:
        path: the ``.mp4`` to write.
        codec: a key of :data:`CODECS`.
        lossless: H.264 on RGB at quantiser 0 (:data:`LOSSLESS`) instead of 4:2:0 at :data:`QUALITY`.
    """

    def __init__(self, path: str | os.PathLike, fps: int, width: int, height: int, codec: str = "h264", lossless: bool = False, extra: str = "lerobot") -> None:
        av = require("av", extra)
        os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole configuration to stderr for every file otherwise
        if width % 2 or height % 2:
            raise DatasetError(path, f"a {width}x{height} image cannot be a 4:2:0 video; width and height must be even")
        if lossless and codec != "h264":
            raise NfmpError(f"lossless video is H.264 on RGB; the {codec} encoder here writes 4:2:0 only")
        encoder, pixels, options = LOSSLESS if lossless else (CODECS[codec], "yuv420p", QUALITY[CODECS[codec]])
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(path), "w")
        self._stream = self._container.add_stream(encoder, rate=fps, options=options)
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, pixels
        self._stream.time_base = Fraction(1, fps)
        self._av = av
        self.frames = 0

    def add(self, image: np.ndarray) -> None:
        frame = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.frames
        self.frames += 1
        for packet in self._stream.encode(frame):
            self._container.mux(packet)

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
