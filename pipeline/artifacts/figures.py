"""Writing matplotlib figures: to a temporary name, then renamed, so a crash never leaves half a PNG."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def save_png(fig, path: Path) -> np.ndarray:
    """Save `fig` as the PNG `path` atomically, close it, and return its (H, W, 3) uint8 RGB pixels."""
    import cv2
    import matplotlib.pyplot as plt
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
