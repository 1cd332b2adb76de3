"""The objects' colours as classes the camera can tell apart, and pixels sorted into them.

Colours are compared by direction in RGB space (the angle between two RGB vectors), which a
brighter or dimmer light, or a camera's gain, leaves unchanged. Object colours closer than
``SAME_CLASS_DEG`` form one class: perception then tells those objects apart by depth and shape
alone, as it does without colour. A pixel belongs to the class whose colour it is nearest, when it
is within ``ACCEPT_DEG`` of it and nearer to it than to the table's and the walls' colours; too
dark or too bright a pixel (no reliable hue) belongs to none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npmo.policies.colors import TABLE_RGB, WALL_RGB, Rgb

# Two object colours nearer than this are one class. The noise of a top pixel's direction is about
# 2 grey levels over ~150 (under a degree); shading on a flat, matte top and white light keep the hue:
# 8 deg keeps the palette's near neighbours (yellow and orange yellow, the two pinks) apart from
# each other only where they really differ.
SAME_CLASS_DEG = 8.0
ACCEPT_DEG = 6.0  # a pixel is of a class within this angle of its colour (and at most half way to the next)
DARK_LEVEL = 25  # a pixel whose brightest channel is below this has no reliable hue
BRIGHT_LEVEL = 250  # nor one whose darkest channel is above this (saturated)
UNKNOWN = -1
# A pixel within this angle of grey (and not too dark or bright) has no hue: white, grey, black.
# Every palette colour is at least 9 deg from grey (``npmo.policies.colors``); the two-colour tiles'
# white core is under 1.
NO_HUE_DEG = 5.0


def _unit(rgb: np.ndarray) -> np.ndarray:
    v = np.asarray(rgb, dtype=np.float64).reshape(-1, 3)
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)


@dataclass(frozen=True)
class ColorClasses:
    object_class: tuple[int, ...]  # per object, its class
    references: np.ndarray  # (C, 3) float32 unit RGB directions of the classes
    backgrounds: np.ndarray  # (B, 3) float32 unit directions of the table and wall colours
    accept_cos: np.ndarray  # (C,) float32: cosine limit per class

    @classmethod
    def build(cls, colors: tuple[Rgb, ...], backgrounds: tuple[Rgb, ...] = (TABLE_RGB, WALL_RGB)) -> "ColorClasses":
        units = _unit(np.array(colors))
        n = len(colors)
        parent = list(range(n))

        def root(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        limit = np.cos(np.radians(SAME_CLASS_DEG))
        for i in range(n):
            for j in range(i + 1, n):
                if float(units[i] @ units[j]) > limit:
                    parent[root(j)] = root(i)
        roots = sorted({root(i) for i in range(n)})
        index = {r: k for k, r in enumerate(roots)}
        object_class = tuple(index[root(i)] for i in range(n))
        refs = _unit(np.array([units[[i for i in range(n) if object_class[i] == k]].mean(axis=0) for k in range(len(roots))]))
        bg = _unit(np.array(backgrounds)) if backgrounds else np.zeros((0, 3))
        accept = []
        for k in range(len(roots)):
            others = np.vstack([np.delete(refs, k, axis=0), bg])
            gap = np.degrees(np.arccos(np.clip(others @ refs[k], -1, 1))).min() if len(others) else 180.0
            accept.append(np.cos(np.radians(min(ACCEPT_DEG, gap / 2))))
        return cls(object_class, refs.astype(np.float32), bg.astype(np.float32), np.array(accept, dtype=np.float32))

    @property
    def count(self) -> int:
        return len(self.references)

    def same_class(self, i: int, j: int) -> bool:
        return self.object_class[i] == self.object_class[j]

    def classify(self, rgb: np.ndarray) -> np.ndarray:
        """(N,) int8 class of each of (N, 3) uint8 pixels (``UNKNOWN`` where none)."""
        px = np.asarray(rgb).reshape(-1, 3)
        out = np.full(len(px), UNKNOWN, dtype=np.int8)
        if len(px) == 0 or self.count == 0:
            return out
        ok = (px.max(axis=1) >= DARK_LEVEL) & (px.min(axis=1) <= BRIGHT_LEVEL)
        v = px[ok].astype(np.float32)
        v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-6)
        cos = v @ self.references.T
        best = np.argmax(cos, axis=1)
        best_cos = cos[np.arange(len(v)), best]
        accepted = best_cos >= self.accept_cos[best]
        if len(self.backgrounds):
            accepted &= best_cos > (v @ self.backgrounds.T).max(axis=1)
        out[np.flatnonzero(ok)[accepted]] = best[accepted].astype(np.int8)
        return out


def without_hue(rgb: np.ndarray) -> np.ndarray:
    """(N,) bool: which of (N, 3) uint8 pixels have no hue (within ``NO_HUE_DEG`` of grey), their
    brightness reliable (``DARK_LEVEL``, ``BRIGHT_LEVEL``)."""
    px = np.asarray(rgb).reshape(-1, 3)
    ok = (px.max(axis=1) >= DARK_LEVEL) & (px.min(axis=1) <= BRIGHT_LEVEL)
    v = px.astype(np.float32)
    cos = v.sum(axis=1) / np.maximum(np.linalg.norm(v, axis=1) * np.sqrt(3.0), 1e-6)
    return ok & (cos >= np.cos(np.radians(NO_HUE_DEG)))


def has_hue(rgb) -> bool:
    """Does the colour ``rgb`` (one sRGB triple) have a hue (``without_hue``'s complement)?"""
    return not bool(without_hue(np.array([rgb], dtype=np.uint8))[0])
