"""Object, table and wall colours of the workcell (what the wrist camera's colour stream sees).

Objects take a scenario's ``color:`` where it names one, else the default palette in order. The
palette is Kenneth Kelly's "colors of maximum contrast" (Kelly 1965, Color Engineering 3(6)) in his
order, so the first k are as distinct from each other as k colours can be, without his white,
black and grey (the table and the walls are grey, and low-saturation colours read as them in
shadow), without the low-saturation buff, yellowish brown and olive green for the same reason, and
without orange yellow, greenish yellow and reddish orange, whose hues lie within 6 degrees (as RGB
directions) of yellow, of yellow and of reddish brown: every two colours left differ by at least 9
degrees, and each differs from the table's and the walls' grey by at least 9. The sRGB values are the commonly used approximations of his ISCC-NBS
centroids. With more objects than colours the palette repeats: perception then tells touching
objects of one colour apart by depth and shape alone.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from npmo.quoting import shown

Rgb = tuple[int, int, int]

# (name, sRGB 0..255), in Kelly's order, less the nine colours named above
KELLY_PALETTE: tuple[tuple[str, Rgb], ...] = (
    ("yellow", (243, 195, 0)),
    ("purple", (135, 86, 146)),
    ("orange", (243, 132, 0)),
    ("light blue", (161, 202, 241)),
    ("red", (190, 0, 50)),
    ("green", (0, 136, 86)),
    ("purplish pink", (230, 143, 172)),
    ("blue", (0, 103, 165)),
    ("yellowish pink", (249, 147, 121)),
    ("violet", (96, 78, 151)),
    ("purplish red", (179, 68, 108)),
    ("reddish brown", (136, 45, 23)),
    ("yellow green", (141, 182, 0)),
)
DEFAULT_PALETTE: tuple[Rgb, ...] = tuple(rgb for _, rgb in KELLY_PALETTE)
NAMED_COLORS: dict[str, Rgb] = {name: rgb for name, rgb in KELLY_PALETTE}

# A grey high-pressure laminate table top (a typical lab bench, e.g. Formica "Fog" ~ RGB 150, 150, 147)
TABLE_RGB: Rgb = (150, 150, 147)
# Walls: light grey, like anodised aluminium extrusion or grey PVC stops (~ RAL 7035 light grey)
WALL_RGB: Rgb = (203, 208, 204)

_HEX = re.compile(r"^#([0-9a-fA-F]{6})$")


def parse_color(value: object) -> Rgb:
    """A colour as a scenario gives it: a palette name (``"red"``), ``"#rrggbb"`` or ``[r, g, b]`` of
    integers 0..255. Raises ValueError saying what was expected."""
    if isinstance(value, str):
        key = value.strip().lower()
        if key in NAMED_COLORS:
            return NAMED_COLORS[key]
        m = _HEX.match(value.strip())
        if m:
            h = m.group(1)
            return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))
        raise ValueError(f"unknown colour {shown(value)}: expected a palette name ({', '.join(NAMED_COLORS)}), "
                         f"'#rrggbb' or [r, g, b]")
    if isinstance(value, Sequence) and len(value) == 3 and all(isinstance(v, int) and not isinstance(v, bool)
                                                               and 0 <= v <= 255 for v in value):
        return (int(value[0]), int(value[1]), int(value[2]))
    raise ValueError(f"colour {shown(value)}: expected a palette name, '#rrggbb' or [r, g, b] of integers 0..255")


def object_colors(colors: Sequence[Rgb | None], num_objects: int) -> tuple[Rgb, ...]:
    """Each object's colour: the one given (``colors[i]``, where the list has one and it is not
    None), else the default palette's i-th (repeating)."""
    out = []
    for i in range(num_objects):
        given = colors[i] if i < len(colors) else None
        out.append(given if given is not None else DEFAULT_PALETTE[i % len(DEFAULT_PALETTE)])
    return tuple(out)
