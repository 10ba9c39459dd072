"""Checks that a PNG the code wrote is a figure: its pixels, not its byte size."""

from pathlib import Path

import numpy as np


def assert_is_a_figure(path, min_size=(300, 120), ink=(0.01, 0.7), colours=3):
    """A figure has a size, ink on a light background (axes, labels, lines: neither blank
    nor a filled block), and several colours (text, lines, markers)."""
    from matplotlib.image import imread

    img = imread(str(Path(path)))
    h, w = img.shape[:2]
    assert w >= min_size[0] and h >= min_size[1], f"{path}: {w}x{h} pixels"
    rgb = img[..., :3].astype(float)
    if rgb.max() > 1.0:
        rgb = rgb / 255.0
    dark = float(np.mean(rgb.mean(axis=-1) < 0.85))
    assert ink[0] <= dark <= ink[1], f"{path}: {dark:.1%} of the pixels are ink"
    distinct = len(np.unique((rgb * 15).round().reshape(-1, 3), axis=0))
    assert distinct >= colours, f"{path}: {distinct} colours"
    return dark
