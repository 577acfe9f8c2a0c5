"""MP4 videos of evaluation chains: both cameras side by side, the instruction written above."""

from __future__ import annotations

from pathlib import Path

import numpy as np

BAND = 40  # text band height: 200 px cameras + 40 = 240, a multiple of the codec's 16-px blocks
FPS = 30


class ChainVideo:
    """Streams the frames of one chain to ``<path>.part.mp4``, renamed to ``path`` on :meth:`close`.

    The rename keeps a video cut short by a dying worker from passing as a finished one.
    """

    def __init__(self, path: str | Path, fps: int = FPS) -> None:
        self.path, self.fps = Path(path), fps
        self._tmp = self.path.with_name(self.path.stem + ".part.mp4")
        self._writer = None

    def add(self, frame: np.ndarray, header: str, instruction: str,
            colour: tuple[int, int, int] = (255, 255, 255)) -> None:
        """Append ``frame`` (H, W, 3 uint8) under a band with a header line and the instruction."""
        import cv2

        band = np.zeros((BAND, frame.shape[1], 3), np.uint8)
        cv2.putText(band, header, (6, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (200, 200, 200), 1, cv2.LINE_AA)
        cv2.putText(band, instruction, (6, 33), cv2.FONT_HERSHEY_SIMPLEX, 0.42, colour, 1, cv2.LINE_AA)
        if self._writer is None:
            import imageio.v2 as imageio

            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = imageio.get_writer(self._tmp, fps=self.fps, codec="libx264", macro_block_size=16)
        self._writer.append_data(np.concatenate([band, frame], axis=0))

    def close(self) -> None:
        """Finish the MP4 (H.264 via imageio-ffmpeg); a video with no frames writes nothing."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            self._tmp.replace(self.path)
