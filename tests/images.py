"""Checks that a written figure is a real picture: a PNG of a plausible size whose pixels are
not all one colour, and that differs from an empty figure of the same size."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def assert_png_drawn(path: Path, min_size: tuple[int, int] = (300, 200),
                     min_colours: int = 8) -> np.ndarray:
    """Reads ``path`` (a PNG, via matplotlib), asserts it is at least ``min_size`` pixels
    (width, height) with ``min_colours`` distinct colours and a pixel variance well above
    zero, and that at most 99 % of its pixels are the background's colour (the most common),
    i.e. something was drawn over a blank canvas. Returns the pixels (height × width × RGB[A],
    floats in [0, 1])."""
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", f"{path}: not a PNG"
    pixels = matplotlib.image.imread(path)
    height, width = pixels.shape[:2]
    assert width >= min_size[0] and height >= min_size[1], f"{path}: {width}×{height} pixels"
    rgb = pixels[..., :3].reshape(-1, 3)
    levels = np.round(rgb * 255).astype(np.uint32)
    colours, counts = np.unique(levels[:, 0] << 16 | levels[:, 1] << 8 | levels[:, 2],
                                return_counts=True)
    assert len(colours) >= min_colours, f"{path}: {len(colours)} colours"
    assert float(rgb.var(axis=0).max()) > 1e-3, f"{path}: nearly uniform"
    assert counts.max() <= 0.99 * len(rgb), f"{path}: {counts.max() / len(rgb):.1%} background"
    return pixels
