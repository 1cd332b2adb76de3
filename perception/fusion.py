"""Several views of one look fused on the extended grid before fitting.

A height map counts flat points per cell (all of them, and those on top of something) and sums the
tops' heights: counts from several frames add, so the fused map's top fraction is every view's
points together (a cell one view could not see, another may have). The table plane is the first
view's (home's, which sees the whole grid). Of the cells the fused map still did not observe, a
cell is *free* where any view saw beyond where a top would be (no top there), and *hidden* where
every view that looked found something nearer in the way.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .evidence import FrameEvidence
from .height_map import HeightMap


def fuse_height_maps(maps: Sequence[HeightMap]) -> HeightMap:
    first = maps[0]
    if len(maps) == 1:
        return first
    e = first.size
    hsum = np.zeros(e * e, dtype=np.float64)
    for m in maps:
        hsum += m._hsum if m._hsum is not None else np.bincount(m._top_bins, weights=m._top_heights, minlength=e * e)
    return HeightMap(sum((m.counts for m in maps), np.zeros_like(first.counts)),
                     sum((m.top for m in maps), np.zeros_like(first.top)), first.pad, first.grid_size, first.plane,
                     first.min_points, _hsum=hsum)


def fuse_evidence(fused: HeightMap, views: Sequence[FrameEvidence]) -> FrameEvidence:
    """``fused`` with free and hidden combined over ``views`` (each computed against ``fused``)."""
    free = np.logical_or.reduce([v.free for v in views])
    hidden = np.logical_and.reduce([v.hidden | v.free for v in views]) & ~free
    return FrameEvidence(fused, free, hidden)
