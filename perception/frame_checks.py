"""What makes a frame unfit to perceive from, said in one line (perception then reports the frame
as bad and places nothing: the cycle looks again; it never invents a pose).

- depth that is not a 2-D float image of the intrinsics' size, or holds NaN or infinite values (a
  camera marks missing depth with 0; NaN means a driver or a conversion went wrong);
- too little valid depth where the grid should be (a covered lens, the camera too near);
- colour of another size than the depth, not (H, W, 3) uint8, or exposed at another time than the
  depth (colour that is not aligned to this depth would put colours on the wrong pixels);
- a saturated colour image (most pixels clipped: blinding light, a wrong exposure). A frame without
  colour is fine: perception works on depth alone.
"""

from __future__ import annotations

import numpy as np

from npmo.drivers.types import DepthFrame

MAX_COLOR_DELAY_S = 0.02  # colour exposed further than this from the depth is not the same instant
MIN_VALID_SHARE = 0.3  # at least this share of the pixels must have depth
MAX_SATURATED_SHARE = 0.5  # at most this share of colour pixels clipped at 255 (or at 0) in every channel
SATURATION_STRIDE = 4  # counted on every 4th pixel of every 4th row (a share needs no more)


def frame_problem(frame: DepthFrame) -> str | None:
    """Why ``frame`` cannot be perceived (one line), or None."""
    depth = np.asarray(frame.depth)
    k = frame.intrinsics
    if depth.ndim != 2 or depth.shape != (k.height, k.width):
        return f"depth frame is {'x'.join(map(str, depth.shape))}, its intrinsics say {k.height}x{k.width}"
    if not np.issubdtype(depth.dtype, np.floating):
        return f"depth frame holds {depth.dtype}, expected float metres (0 where invalid)"
    bad = ~np.isfinite(depth)
    if bad.any():
        return f"depth frame has {int(bad.sum())} NaN or infinite pixels (missing depth must read 0)"
    valid = float(np.mean(depth > 0)) if depth.size else 1.0
    if valid < MIN_VALID_SHARE:
        return (f"depth frame has valid depth on {100 * valid:.0f} % of the pixels "
                f"(at least {100 * MIN_VALID_SHARE:.0f} % needed: lens covered, too near, or a dropout)")
    return _color_problem(frame, depth.shape)


def _color_problem(frame: DepthFrame, shape: tuple[int, ...]) -> str | None:
    if frame.color is None:
        return None
    color = np.asarray(frame.color)
    if color.ndim != 3 or color.shape[2] != 3 or color.dtype != np.uint8:
        return f"colour frame is {'x'.join(map(str, color.shape))} {color.dtype}, expected HxWx3 uint8 RGB"
    if color.shape[:2] != shape:
        return (f"colour frame is {color.shape[0]}x{color.shape[1]}, the depth {shape[0]}x{shape[1]}: "
                "colour must be aligned to the depth")
    if frame.color_timestamp is None:
        return "colour frame has no timestamp: cannot tell it was taken with the depth"
    delay = abs(float(frame.color_timestamp) - float(frame.timestamp))
    if delay > MAX_COLOR_DELAY_S:
        return (f"colour frame taken {delay * 1000:.0f} ms from the depth (at most {MAX_COLOR_DELAY_S * 1000:.0f} ms): "
                "not the same instant")
    sample = color[::SATURATION_STRIDE, ::SATURATION_STRIDE]
    share = float(np.mean((sample.min(axis=2) >= 255) | (sample.max(axis=2) <= 0)))
    if share > MAX_SATURATED_SHARE:
        return f"colour frame saturated: {100 * share:.0f} % of the pixels clipped (check exposure and lighting)"
    return None
