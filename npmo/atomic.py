"""New output files written whole or not at all, and never over an existing one.

Every output npmo writes once (JSON, plots, instance files, calibration files, schemas) goes through
:func:`write_new`: the content is written to a temporary file beside the target, then hard-linked to
the target's name. ``os.link`` fails where the name exists, so nothing is ever replaced, not even a
file that appeared after the command's checks; a failure while writing (a full disk, an exception in
the writer) leaves no half-written file behind, only the error.
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Callable
from pathlib import Path


def write_new(path: str | os.PathLike, write: Callable[[str], object]) -> None:
    """Create ``path`` with what ``write(temporary_path)`` writes there. Raises FileExistsError
    where ``path`` exists (it is left untouched), and whatever ``write`` or the file system raise
    (nothing is left at ``path`` then). The temporary file keeps ``path``'s suffix, so writers that
    pick a format by extension (matplotlib) write the right one."""
    target = Path(path)
    tmp = os.path.join(os.path.dirname(os.path.abspath(target)), f".{target.name}.{secrets.token_hex(6)}.tmp{target.suffix}")
    os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))  # the umask's permissions, as open() gives
    mode = stat.S_IMODE(os.stat(tmp).st_mode)
    try:
        write(tmp)
        os.chmod(tmp, mode)  # a writer that replaced the file (safetensors does) may have made it private
        os.link(tmp, target)
    finally:
        os.unlink(tmp)


def write_new_bytes(path: str | os.PathLike, data: bytes) -> None:
    """:func:`write_new` of ``data``."""
    write_new(path, lambda tmp: Path(tmp).write_bytes(data))


def write_new_text(path: str | os.PathLike, text: str) -> None:
    """:func:`write_new` of ``text`` (UTF-8)."""
    write_new(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))


def save_new_figure(fig, path: str | os.PathLike, dpi: int = 120) -> None:
    """A matplotlib figure saved to a new file (format from ``path``'s extension), then closed."""
    import matplotlib.pyplot as plt

    try:
        write_new(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
    finally:
        plt.close(fig)
