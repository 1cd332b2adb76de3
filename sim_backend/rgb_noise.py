"""Noise for rendered (perfect) RGB images: seeded, switchable off.

Per-pixel Gaussian noise (sensor read and shot noise, about 2 grey levels on a typical webcam-
class sensor in good light), a per-frame gain (auto-exposure flicker), then quantisation to uint8.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RGBNoise:
    enabled: bool = True
    sigma_levels: float = 2.0  # per-pixel Gaussian noise, grey levels of 255
    gain_sigma: float = 0.02  # per-frame relative brightness change

    def apply(self, image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        img = np.asarray(image)
        if not self.enabled:
            return img.copy()
        out = img.astype(np.float32) * np.float32(1.0 + self.gain_sigma * rng.standard_normal())
        out += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(self.sigma_levels)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)
