"""Episode videos: agentview and wrist side by side, one frame per control step, written atomically."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from vvlaps.io import atomic_path
from vvlaps.sim.types import AGENTVIEW, WRIST, CameraSpec

VIDEO_CAMERAS = (CameraSpec(AGENTVIEW, 256, 256), CameraSpec(WRIST, 256, 256))
FPS = 20  # LIBERO's control frequency: the video plays in real time


class VideoRecorder:
    """Collects frames in memory and writes an mp4 (H.264 via imageio-ffmpeg) on `save`."""

    def __init__(self, path: str | os.PathLike, cameras: tuple[CameraSpec, ...] = VIDEO_CAMERAS) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".gif"):
            from vvlaps.errors import ConfigError

            raise ConfigError(f"video path {self.path} must end in .mp4 or .gif", "e.g. --video episode.mp4")
        self.cameras = cameras
        self.frames: list[np.ndarray] = []

    def capture(self, sim) -> None:
        self.frames.append(np.concatenate([sim.render(c) for c in self.cameras], axis=1))

    def save(self) -> Path:
        import imageio.v2 as imageio

        with atomic_path(self.path) as tmp:
            if self.path.suffix.lower() == ".gif":
                imageio.mimsave(tmp, self.frames, duration=1000 / FPS)
            else:
                with imageio.get_writer(tmp, fps=FPS, codec="libx264", quality=7, macro_block_size=8) as w:
                    for f in self.frames:
                        w.append_data(f)
        return self.path
