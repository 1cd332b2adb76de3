"""An SR300-like depth noise model for rendered (perfect) depth, seeded and switchable off.

Three effects a coded-light camera shows on a table top: Gaussian noise growing with the square
of depth, pixels missing at depth edges (the projector's pattern is shadowed or smeared there),
and quantisation to the sensor's depth unit. Pixels outside the sensor's range read 0 (invalid).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DepthNoise:
    enabled: bool = True
    sigma_base_m: float = 0.0004  # noise at zero range
    sigma_per_m2: float = 0.0016  # growth with depth squared: ~0.8 mm at 0.45 m
    edge_jump_m: float = 0.004  # a neighbour this much nearer/farther marks a depth edge
    edge_dropout: float = 0.7  # chance an edge pixel is missing
    random_dropout: float = 0.002
    depth_unit_m: float = 0.000125
    min_range_m: float = 0.2
    max_range_m: float = 1.5

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy float32 copy of a planar depth image (metres); 0 marks invalid pixels."""
        z = np.asarray(depth, dtype=np.float32)
        out: np.ndarray = z.copy()
        valid = (z >= self.min_range_m) & (z <= self.max_range_m)
        if self.enabled:
            sigma = self.sigma_base_m + self.sigma_per_m2 * z * z
            out = out + rng.standard_normal(z.shape, dtype=np.float32) * sigma.astype(np.float32)
            jump = np.zeros(z.shape, dtype=bool)
            dz_x = np.abs(np.diff(z, axis=1)) > self.edge_jump_m
            dz_y = np.abs(np.diff(z, axis=0)) > self.edge_jump_m
            jump[:, 1:] |= dz_x
            jump[:, :-1] |= dz_x
            jump[1:, :] |= dz_y
            jump[:-1, :] |= dz_y
            drop = (jump & (rng.random(z.shape) < self.edge_dropout)) | (rng.random(z.shape) < self.random_dropout)
            valid &= ~drop
            out = np.round(out / self.depth_unit_m) * self.depth_unit_m
        out = out.astype(np.float32)
        out[~valid] = 0.0
        return out
