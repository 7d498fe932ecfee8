"""Encoding drawn frames into the clip files the labelling page plays: VP9 WebM (default) or animated WebP.

A clip is written whole under a temporary name and renamed into place, so a reader never sees half a file.

- ``"webm"``: VP9 in WebM, through the ffmpeg binary that the ``imageio-ffmpeg`` wheel ships (no system
  ffmpeg needed). Constant quality (``crf``) under a bitrate budget, one thread, 4:2:0. About 4x smaller
  than the WebP at the same fidelity (``benchmarks/results/clip_render.json``); every current browser
  decodes VP9, Debian's Chromium included (H.264 is missing from some Chromium builds).
- ``"webp"``: animated WebP through Pillow, the format of labelling directories made before WebM.

Example:
    >>> import tempfile, numpy as np
    >>> from pathlib import Path
    >>> frames = np.zeros((10, 24, 32, 3), dtype=np.uint8)
    >>> path = write_webm(frames, Path(tempfile.mkdtemp()) / "clip.webm", fps=25.0, crf=32)
    >>> path.read_bytes()[:4].hex(), media_type(path)  # the EBML magic that starts every WebM file
    ('1a45dfa3', 'video/webm')
"""

from __future__ import annotations

import math
import subprocess
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from pbrl_envs.atomic import atomic_path

MEDIA_TYPES: dict[str, str] = {".webm": "video/webm", ".webp": "image/webp"}
"""The Content-Type of each clip file extension (:data:`CLIP_FORMATS` plus the leading dot)."""

CLIP_FORMATS: tuple[str, ...] = ("webm", "webp")
"""The clip formats :class:`pbrl_envs.human.render.ClipConfig` accepts; also the clip files' extensions."""

MAX_CRF = 63
"""VP9's coarsest quality."""

_LOG_SIZE_PER_CRF = 0.06
"""How much smaller (in log bytes) a VP9 clip gets per crf step: 0.06-0.065 at crf 32-40 on MuJoCo scenes
(``benchmarks/results/clip_render.json``). A clip over budget is re-encoded at the crf this predicts fits
(one re-encode as a rule; a miss costs one more, a step coarser)."""

VP9_ARGS: tuple[str, ...] = ("-c:v", "libvpx-vp9", "-b:v", "0", "-deadline", "good", "-cpu-used", "4")
"""libvpx-vp9 in constant-quality mode (``-b:v 0`` with ``-crf``) at its middle speed setting."""


def media_type(path: str | Path) -> str:
    """The Content-Type to serve the clip file ``path`` with (``application/octet-stream`` if unknown)."""
    return MEDIA_TYPES.get(Path(path).suffix.lower(), "application/octet-stream")


def _check_frames(frames: np.ndarray) -> np.ndarray:
    frames = np.ascontiguousarray(frames)
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0:
        shape = f"dtype {frames.dtype}, shape {frames.shape}"
        raise ValueError(f"frames must be uint8 with shape (T >= 1, height, width, 3), got {shape}")
    return frames


def ffmpeg_write(
    frames: np.ndarray, path: str | Path, *, fps: float, container: str, codec_args: Sequence[str]
) -> Path:
    """Encode ``frames`` (uint8 ``(T, height, width, 3)``, RGB) with imageio-ffmpeg's ffmpeg into ``path``.

    Args:
        frames: The clip's frames.
        path: The file to write (replaced whole once complete).
        fps: Frames per second of playback.
        container: ffmpeg's muxer name (``"webm"``, ``"mp4"``, ...), given explicitly rather than guessed
            from the file name.
        codec_args: Output options: codec, pixel format, quality (e.g. :data:`VP9_ARGS` and ``-crf``).

    Raises:
        RuntimeError: ffmpeg failed; the message holds the end of its error output.
    """
    import imageio_ffmpeg

    frames = _check_frames(frames)
    path = Path(path)
    height, width = frames.shape[1:3]
    with atomic_path(path) as temporary:
        command = [
            imageio_ffmpeg.get_ffmpeg_exe(), "-nostdin", "-v", "error", "-y",
            "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", f"{float(fps):g}",
            "-i", "-",
            "-an", *codec_args, "-threads", "1", "-fflags", "+bitexact", "-flags", "+bitexact",
            "-f", container, str(temporary),
        ]  # fmt: skip
        result = subprocess.run(command, input=frames.tobytes(), capture_output=True, check=False)
        if result.returncode != 0:
            error = " ".join(result.stderr.decode(errors="replace").split())[
                :600
            ]  # the first error is the cause
            raise RuntimeError(f"ffmpeg could not write {path.name} (exit {result.returncode}): {error}")
    return path


def write_webm(
    frames: np.ndarray, path: str | Path, *, fps: float, crf: int, max_kbps: float | None = None
) -> Path:
    """``frames`` as a VP9 WebM at constant quality ``crf`` (0-63, lower is sharper and bigger).

    Args:
        frames: uint8 ``(T, height, width, 3)``, RGB.
        path: The file to write (replaced whole once complete).
        fps: Frames per second of playback.
        crf: The quality to encode at.
        max_kbps: The most kilobits a second of clip may take, or ``None``. A clip over it (fast camera
            motion over a fine floor pattern costs the most) is encoded again at the higher ``crf`` that its
            size predicts, until it fits (or reaches crf 63): ``crf`` is a quality, the budget a bound.

    Raises:
        ValueError: ``crf`` is not an int in [0, 63], or ``max_kbps`` not positive.

    Browsers loop it with ``<video loop>``. It is tagged BT.601, the matrix ffmpeg converts RGB with, so
    players show the colours that were drawn.
    """
    frames = _check_frames(frames)
    if isinstance(crf, bool) or not isinstance(crf, int) or not 0 <= crf <= MAX_CRF:
        raise ValueError(f"crf must be an int in [0, {MAX_CRF}], got {crf!r}")
    if max_kbps is not None and not float(max_kbps) > 0:
        raise ValueError(f"max_kbps must be None or positive, got {max_kbps!r}")
    budget = None if max_kbps is None else float(max_kbps) * 1000 / 8 * len(frames) / float(fps)
    colour = ("-colorspace", "smpte170m", "-color_range", "tv")  # what VP9's own header can say
    while True:
        codec = (*VP9_ARGS, "-crf", str(crf), "-pix_fmt", "yuv420p", *colour)
        path = ffmpeg_write(frames, path, fps=fps, container="webm", codec_args=codec)
        size = path.stat().st_size
        if budget is None or size <= budget or crf >= MAX_CRF:
            return path
        crf = min(MAX_CRF, crf + max(1, math.ceil(math.log(size / budget) / _LOG_SIZE_PER_CRF)))


def write_webp(frames: np.ndarray, path: str | Path, *, fps: float, quality: int) -> Path:
    """``frames`` as a looping animated WebP at ``quality`` (0-100), Pillow's fastest method."""
    from PIL import Image

    path = Path(path)
    images = [Image.fromarray(frame) for frame in _check_frames(frames)]
    with atomic_path(path) as temporary:
        images[0].save(
            temporary,
            format="WEBP",
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / float(fps)),
            loop=0,
            quality=int(quality),
            method=0,
        )
    return path
