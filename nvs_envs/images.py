"""Image resizing shared by the dataset store and the learned models' inputs, so that an image
stored at a model's size is exactly what the model would have made of the full render."""

from __future__ import annotations

import cv2
import numpy as np


def resize_images(images: np.ndarray, size: int) -> np.ndarray:
    """(N, H, W, C) or (H, W, C) uint8 -> the same at size x size (area interpolation; no-op at size)."""
    if images.shape[-3] == size and images.shape[-2] == size:
        return images
    if images.ndim == 3:
        return cv2.resize(images, (size, size), interpolation=cv2.INTER_AREA)
    return np.stack([cv2.resize(im, (size, size), interpolation=cv2.INTER_AREA) for im in images])
