"""One cell of a frame grid, shared by docs/make_suite_frames.py and docs/make_dmcr_frames.py."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes


def show_frame(
    axis: Axes, image: np.ndarray, row_label: str | None, column_title: str | None, size: int
) -> None:
    """Draw a 64×64 frame without ticks; label it when it opens a row or a column."""
    axis.imshow(image, interpolation="nearest")
    axis.set_xticks([])
    axis.set_yticks([])
    if row_label is not None:
        axis.set_ylabel(row_label, fontsize=size)
    if column_title is not None:
        axis.set_title(column_title, fontsize=size)
