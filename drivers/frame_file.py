"""Depth-frame recordings: the project's own file format, its writer, its reader, and a camera
wrapper that records what it passes on.

A recording is a directory ``NAME.frames/``::

    meta.json      format "npmo-depth-frames/1", camera (model, serial, source, ...), intrinsics,
                   distortion, depth_scale (metres per unit), created_utc; written once, first
    frames.jsonl   one JSON object per frame and line: index, timestamp (s), file, and where known
                   T_base_camera and T_base_tcp (4 x 4, row-major nested lists); a frame with colour
                   also color_file and color_timestamp (s)
    depth_000000.png ...  16-bit grayscale PNGs of the raw depth units (0 = invalid), lossless
    color_000000.png ...  for frames with colour (an RGB-D camera's, aligned to the depth): 8-bit
                   RGB PNGs of the depth's size, lossless; meta.json's ``color`` says so

Why this shape: the PNGs are what a depth camera delivers (z16 units), readable by any image tool;
the JSON files are readable by eye; and the writer is append-only and crash tolerant. Each PNG is
written under a temporary name and renamed, and only then is its line appended and flushed, so a
killed writer leaves every frame that has a line readable (at worst a torn last line, which the
reader drops and reports in ``partial_tail``). A writer never touches an existing path.

Colour beside depth: a frame whose DepthFrame carries ``color`` gets its colour PNG (written and
renamed into place before the depth PNG) and ``color_file`` in its line; frames without colour
have neither, so one recording may hold both and a recording from before colour reads as it did
(depth only). The reader gives each frame's colour back bit for bit, or None.

Depth in metres converts to units as ``round(m / depth_scale)``: the round trip is exact to
``depth_scale / 2``; with the camera's own depth_scale (a RealSense) it is exact. Pixels that are
not finite, not positive or beyond 65535 units are written as 0 (invalid) and counted in the frame's
``invalid_written`` so nothing is dropped silently.

Colour recordings (``npmo-color-frames/1``) are the same layout with ``kind: "color"`` in
``meta.json`` and 8-bit RGB PNGs ``color_000000.png``: meta.json holds the image ``size``
[width, height], the ``intrinsics`` the camera reported with its frames (null when it reports
none: calibration then measures them) and the ``distortion`` coefficients in OpenCV's order
(model ``opencv``), no depth_scale. The PNGs are ordinary RGB PNGs (any viewer shows them right);
they are lossless, so a replayed frame is the recorded one bit for bit. The index file, the
atomic writes and the torn-tail rule are the depth format's. The depth reader refuses a colour
recording by its format, and the colour reader a depth one.

What the two formats share is written once: the writing rules in ``_RecordingWriter``, the index,
PNG-header and meta.json checks in ``_RecordingReader`` (and ``_read_index``, ``_load_meta``), the
pass-through recording in ``_RecordingCamera``; each format's class adds its own meta and pixels.
"""

from __future__ import annotations

import json
import math
import os
import struct
from abc import ABC, abstractmethod
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable, Iterator, Self

import numpy as np

from npmo.quoting import shown

from .errors import DriverError, NotConnectedError
from .interfaces import Camera, ColorCamera, DepthCamera
from .types import CameraIntrinsics, ColorFrame, DepthFrame

FORMAT = "npmo-depth-frames/1"
# meta.json's ``color`` of a depth recording: what a frame's colour is, where it has one
COLOR_BESIDE_DEPTH = ("8-bit RGB PNG per frame with colour (its line's color_file, color_timestamp), aligned to the "
                      "depth pixel for pixel (the same intrinsics); frames without colour have none")
COLOR_FORMAT = "npmo-color-frames/1"
META = "meta.json"
INDEX = "frames.jsonl"
MAX_UNITS = 65535
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


class FrameFileError(DriverError):
    """A depth-frame recording that cannot be written or read; the message names the file and key."""


@dataclass(frozen=True)
class Distortion:
    """A lens distortion model by name (librealsense's names: none, brown_conrady,
    inverse_brown_conrady, modified_brown_conrady, ...) and its coefficients, in the model's order."""

    model: str = "none"
    coeffs: tuple[float, ...] = ()


@dataclass(frozen=True)
class FrameRecordInfo:
    """What a recording says about its camera."""

    intrinsics: CameraIntrinsics
    depth_scale: float  # metres per unit
    camera: dict[str, Any]  # model, serial, source, and whatever else the camera reports
    distortion: Distortion = Distortion()
    created_utc: str = ""


def metres_to_units(depth: np.ndarray, depth_scale: float) -> tuple[np.ndarray, int]:
    """(uint16 units, pixels written as 0 that were not 0 or already invalid): invalid is 0."""
    z = np.asarray(depth, dtype=np.float64)
    units = np.zeros(z.shape, dtype=np.uint16)
    with np.errstate(invalid="ignore"):
        scaled = np.round(z / depth_scale)
        ok = np.isfinite(scaled) & (scaled >= 1) & (scaled <= MAX_UNITS)
    units[ok] = scaled[ok].astype(np.uint16)
    dropped = int(np.count_nonzero(~ok & (z != 0)))
    return units, dropped


def units_to_metres(units: np.ndarray, depth_scale: float) -> np.ndarray:
    """float32 metres from raw units; 0 stays 0 (the same conversion for recordings and cameras)."""
    return (np.asarray(units, dtype=np.float64) * depth_scale).astype(np.float32)


def _intrinsics_json(k: CameraIntrinsics) -> dict:
    return {"width": int(k.width), "height": int(k.height), "fx": float(k.fx), "fy": float(k.fy),
            "cx": float(k.cx), "cy": float(k.cy)}


def _pose_json(T: np.ndarray | None, what: str) -> list | None:
    if T is None:
        return None
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise FrameFileError(f"{what} must be a finite 4 x 4 pose, got shape {T.shape}")
    return T.tolist()


def check_new_recording(path: str | os.PathLike) -> None:
    """Refuse, before any work, a path that exists or whose folder does not."""
    p = Path(path)
    if os.path.lexists(p):
        raise FrameFileError(f"{p} exists; choose another recording (nothing is overwritten)")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise FrameFileError(f"{p}: the folder {parent} does not exist")


class _RecordingWriter:
    """What both writers share (the format's writing rules, in one place): a new directory
    (nothing is overwritten), ``meta.json`` written first and atomically, each frame's PNG written
    under a temporary name and renamed into place before its line is appended and flushed
    (``fsync``: each also synced to disk), and the index file's life (``closed``, ``close``, a
    context manager). A subclass checks what it is given, builds the meta and encodes a frame."""

    path: Path
    fsync: bool
    _png_prefix: str  # frame n is PREFIX_00000n.png

    def _create(self, meta: dict[str, Any]) -> None:
        """Make the directory, write ``meta`` and open the empty index."""
        try:
            self.path.mkdir(parents=False)
        except FileExistsError:
            raise FrameFileError(f"{self.path} exists; choose another recording (nothing is overwritten)") from None
        except OSError as exc:
            raise FrameFileError(f"{self.path}: cannot create the recording: {exc.strerror or exc}") from None
        self._write_atomic(self.path / META, (json.dumps(meta, indent=1) + "\n").encode())
        self._index = open(self.path / INDEX, "x", encoding="utf-8")
        self.count = 0

    @property
    def closed(self) -> bool:
        return self._index.closed

    def _check_open(self) -> None:
        if self.closed:
            raise FrameFileError(f"{self.path}: the recording is closed")

    def _write_atomic(self, target: Path, data: bytes) -> None:
        tmp = target.with_name(target.name + ".tmp")
        with open(tmp, "xb") as f:
            f.write(data)
            if self.fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, target)

    def _write_png(self, name: str, pixels: np.ndarray) -> None:
        """``pixels`` (as OpenCV writes them) as the PNG ``name``, written under a temporary name
        (synced with ``fsync``) and renamed into place."""
        import cv2

        tmp = self.path / (name + ".tmp.png")
        if not cv2.imwrite(str(tmp), pixels):
            raise FrameFileError(f"{tmp}: OpenCV could not write the PNG")
        if self.fsync:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        os.replace(tmp, self.path / name)

    def _write_frame(self, pixels: np.ndarray, timestamp: float, T_base_camera: np.ndarray | None,
                     T_base_tcp: np.ndarray | None, extra: dict[str, Any] | None = None) -> int:
        """Frame ``count``: ``pixels`` (as OpenCV writes them) as its PNG, renamed into place, then
        its line (``extra`` keys last) appended and flushed; returns its index."""
        index = self.count
        name = f"{self._png_prefix}_{index:06d}.png"
        self._write_png(name, pixels)
        line: dict[str, Any] = {"index": index, "timestamp": float(timestamp), "file": name}
        for key, T in (("T_base_camera", T_base_camera), ("T_base_tcp", T_base_tcp)):
            pose = _pose_json(T, f"{self.path}: frame {index} {key}")
            if pose is not None:
                line[key] = pose
        line.update(extra or {})
        self._index.write(json.dumps(line) + "\n")
        self._index.flush()
        if self.fsync:
            os.fsync(self._index.fileno())
        self.count += 1
        return index

    def close(self) -> None:
        if not self._index.closed:
            self._index.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _utc_now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _camera_json(camera_info: dict[str, Any] | None) -> dict[str, Any]:
    """meta.json's ``camera``: model, serial and source always there (null when not known)."""
    return {"model": None, "serial": None, "source": None, **(camera_info or {})}


class FrameFileWriter(_RecordingWriter):
    """Writes a new recording, one frame at a time (``append``), flushed after each frame.

    The directory must not exist (nothing is overwritten); ``meta.json`` is written at once, so an
    empty recording is still a valid one."""

    _png_prefix = "depth"

    def __init__(self, path: str | os.PathLike, intrinsics: CameraIntrinsics, depth_scale: float,
                 camera_info: dict[str, Any] | None = None, distortion: Distortion = Distortion(),
                 fsync: bool = False):
        self.path = Path(path)
        if not (isinstance(depth_scale, (int, float)) and math.isfinite(depth_scale) and depth_scale > 0):
            raise FrameFileError(f"{self.path}: depth_scale must be a positive number of metres per unit, got {shown(depth_scale)}")
        _check_intrinsics(_intrinsics_json(intrinsics), f"{self.path}")
        self.intrinsics = intrinsics
        self.depth_scale = float(depth_scale)
        self.fsync = fsync
        self._create({
            "format": FORMAT,
            "created_utc": _utc_now(),
            "camera": _camera_json(camera_info),
            "intrinsics": _intrinsics_json(intrinsics),
            "distortion": {"model": distortion.model, "coeffs": [float(c) for c in distortion.coeffs]},
            "depth_scale": self.depth_scale,
            "depth_units": "uint16 PNG, metres = value * depth_scale, 0 = invalid",
            "color": COLOR_BESIDE_DEPTH,
        })

    def append(self, frame: DepthFrame, T_base_tcp: np.ndarray | None = None) -> int:
        """Add one frame (depth in metres, and its colour where it has one) and return its index."""
        return self.append_units(*self._units(frame), frame.timestamp, frame.T_base_camera, T_base_tcp,
                                 frame.color, frame.color_timestamp)

    def _units(self, frame: DepthFrame) -> tuple[np.ndarray, int]:
        k = self.intrinsics
        if frame.depth.shape != (k.height, k.width):
            raise FrameFileError(f"{self.path}: frame {self.count} is {frame.depth.shape[1]} x {frame.depth.shape[0]}, "
                                 f"the recording's intrinsics say {k.width} x {k.height}")
        return metres_to_units(frame.depth, self.depth_scale)

    def append_units(self, units: np.ndarray, dropped: int, timestamp: float, T_base_camera: np.ndarray | None = None,
                     T_base_tcp: np.ndarray | None = None, color: np.ndarray | None = None,
                     color_timestamp: float | None = None) -> int:
        """Add one frame of raw uint16 units (what a camera delivered), with its aligned colour
        (RGB uint8 of the depth's size) where it has one, and return its index."""
        self._check_open()
        k = self.intrinsics
        units = np.asarray(units)
        if units.dtype != np.uint16 or units.shape != (k.height, k.width):
            raise FrameFileError(f"{self.path}: frame {self.count} must be uint16 {k.height} x {k.width}, "
                                 f"got {units.dtype} {units.shape}")
        extra: dict[str, Any] = {"invalid_written": dropped} if dropped else {}
        if color is not None:
            extra.update(self._write_color(color, color_timestamp))
        return self._write_frame(units, timestamp, T_base_camera, T_base_tcp, extra or None)

    def _write_color(self, color: np.ndarray, color_timestamp: float | None) -> dict[str, Any]:
        """Frame ``count``'s colour PNG, renamed into place; the keys its line gets."""
        k = self.intrinsics
        image = np.asarray(color)
        if image.dtype != np.uint8 or image.shape != (k.height, k.width, 3):
            raise FrameFileError(f"{self.path}: frame {self.count}'s colour must be RGB uint8 {k.height} x {k.width} x 3 "
                                 f"(aligned to the depth), got {image.dtype} {image.shape}")
        name = f"color_{self.count:06d}.png"
        self._write_png(name, np.ascontiguousarray(image[:, :, ::-1]))  # OpenCV writes BGR as an RGB PNG
        keys: dict[str, Any] = {"color_file": name}
        if color_timestamp is not None:
            keys["color_timestamp"] = float(color_timestamp)
        return keys


def _number(d: dict, key: str, where: str, positive: bool = False) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise FrameFileError(f"{where}: {key} must be a {'positive ' if positive else ''}number, got {shown(v)}")
    return float(v)


def _check_intrinsics(d: Any, where: str) -> CameraIntrinsics:
    where = f"{where} intrinsics"
    if not isinstance(d, dict):
        raise FrameFileError(f"{where}: expected a mapping, got {type(d).__name__}")
    for key in ("width", "height"):
        v = d.get(key)
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise FrameFileError(f"{where}: {key} must be a positive integer, got {shown(v)}")
    return CameraIntrinsics(d["width"], d["height"], _number(d, "fx", where, True), _number(d, "fy", where, True),
                            _number(d, "cx", where), _number(d, "cy", where))


def _png_header(path: Path) -> tuple[int, int, int, int]:
    """(width, height, bit depth, colour type) from a PNG's IHDR, without decoding it."""
    with open(path, "rb") as f:
        head = f.read(29)
    if len(head) < 29 or head[:8] != _PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    w, h, depth, colour = struct.unpack(">IIBB", head[16:26])
    return w, h, depth, colour


@dataclass(frozen=True)
class _Entry:
    index: int
    timestamp: float
    file: str
    T_base_camera: np.ndarray | None
    T_base_tcp: np.ndarray | None
    line: int
    color_file: str | None = None  # the frame's aligned colour PNG (depth recordings), None: no colour
    color_timestamp: float | None = None


def _read_index(path: Path) -> tuple[list[_Entry], bool]:
    """``frames.jsonl``'s entries and whether its last line was torn (dropped)."""
    index_path = path / INDEX
    try:
        text = index_path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return [], False  # a writer killed between meta.json and frames.jsonl: no frames
    except (OSError, UnicodeDecodeError) as exc:
        raise FrameFileError(f"{index_path}: not readable: {exc}") from None
    lines = text.split("\n")
    torn = lines.pop()  # "" when the file ends with a newline; else an unfinished last line
    partial_tail = bool(torn.strip())
    entries: list[_Entry] = []
    for n, raw in enumerate(lines, start=1):
        where = f"{index_path} line {n}"
        try:
            d = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise FrameFileError(f"{where}: not JSON ({exc.msg})") from None
        except RecursionError:  # an index line is one flat object; ``[[[[...`` is no index
            raise FrameFileError(f"{where}: nested too deeply to be an index line") from None
        if not isinstance(d, dict):
            raise FrameFileError(f"{where}: expected a JSON object")
        if d.get("index") != len(entries):
            raise FrameFileError(f"{where}: index is {shown(d.get('index'))}, expected {len(entries)}")
        where = f"{index_path} frame {len(entries)}"
        stamp = _number(d, "timestamp", where)
        name = _png_name(d, "file", where)
        color_file = _png_name(d, "color_file", where) if "color_file" in d else None
        color_stamp = _number(d, "color_timestamp", where) if "color_timestamp" in d else None
        poses: list[np.ndarray | None] = []
        for key in ("T_base_camera", "T_base_tcp"):
            v = d.get(key)
            if v is None:
                poses.append(None)
                continue
            try:
                T = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                T = np.zeros(0)
            if T.shape != (4, 4) or not np.all(np.isfinite(T)):
                raise FrameFileError(f"{where}: {key} must be a 4 x 4 matrix of numbers")
            poses.append(T)
        entries.append(_Entry(len(entries), stamp, name, poses[0], poses[1], n, color_file, color_stamp))
    return entries, partial_tail


def _png_name(d: dict, key: str, where: str) -> str:
    """A line's PNG file name (``key``): a plain name inside the recording's directory."""
    name = d.get(key)
    if not isinstance(name, str) or not name or "/" in name or "\\" in name or name.startswith("."):
        raise FrameFileError(f"{where}: {key} must be a PNG name inside the recording, got {shown(name)}")
    return name


def _load_meta(path: Path, name: str, kind: str, other_format: str, other_kind: str) -> tuple[Path, dict]:
    """``path``'s meta.json as a mapping, for a reader of ``name`` (``kind`` frames); a recording of
    ``other_format`` (``other_kind``) is refused by name. Its own format the reader checks."""
    meta_path = path / META
    if not path.is_dir():
        raise FrameFileError(f"{path}: no such {name} (expected a directory with {META})")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FrameFileError(f"{meta_path}: missing (not a {name})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FrameFileError(f"{meta_path}: not readable JSON: {exc}") from None
    except RecursionError:
        raise FrameFileError(f"{meta_path}: nested too deeply to be a {META}") from None
    if not isinstance(meta, dict):
        raise FrameFileError(f"{meta_path}: expected a JSON object")
    if meta.get("format") == other_format:
        raise FrameFileError(f"{meta_path}: a {other_kind} recording ({other_format}), not {kind} frames")
    return meta_path, meta


def _camera(meta: dict, meta_path: Path) -> dict[str, Any]:
    camera = meta.get("camera", {})
    if not isinstance(camera, dict):
        raise FrameFileError(f"{meta_path}: camera must be a mapping, got {type(camera).__name__}")
    return camera


class _RecordingReader(ABC):
    """What both readers share: ``frames.jsonl``'s entries (a torn last line dropped and reported
    in ``partial_tail``), each frame's PNG found and its header read with one-line errors,
    ``validate``, indexing and iteration. A subclass reads meta.json (with :func:`_load_meta`),
    says what a frame's PNG must be (``_check_png``) and decodes a frame (``frame``)."""

    path: Path
    _entries: list[_Entry]
    partial_tail: bool  # the last line was torn (a writer killed mid-line) and dropped

    def _read_entries(self) -> None:
        self._entries, self.partial_tail = _read_index(self.path)

    def __len__(self) -> int:
        return len(self._entries)

    def T_base_tcp(self, i: int) -> np.ndarray | None:
        return self._entries[i].T_base_tcp

    def _png(self, i: int, name: str | None = None) -> Path:
        """Frame ``i``'s PNG (``name``: another of its PNGs, its colour beside the depth)."""
        if not 0 <= i < len(self._entries):
            raise FrameFileError(f"{self.path}: no frame {i} (the recording holds {len(self._entries)})")
        return self.path / (name or self._entries[i].file)

    def _header(self, i: int, name: str | None = None) -> tuple[Path, int, int, int, int]:
        """Frame ``i``'s PNG (or its PNG ``name``) and its (width, height, bit depth, colour type), not decoded."""
        png = self._png(i, name)
        try:
            return (png, *_png_header(png))
        except FileNotFoundError:
            raise FrameFileError(f"{png}: missing (frame {i} of {self.path / INDEX})") from None
        except (OSError, ValueError) as exc:
            raise FrameFileError(f"{png}: frame {i} is not a readable PNG ({exc})") from None

    @abstractmethod
    def _check_png(self, i: int) -> Path:
        """Frame ``i``'s PNG, its header checked against the recording's size and pixel format."""

    def validate(self) -> Self:
        """Check every frame's PNG header (present, the recording's size and pixel format) without decoding."""
        for i in range(len(self._entries)):
            self._check_png(i)
        return self

    @abstractmethod
    def frame(self, i: int) -> Any:
        """Frame ``i``, decoded (its PNG checked first)."""

    def __getitem__(self, i: int) -> Any:
        return self.frame(i)

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self._entries)):
            yield self.frame(i)


class FrameFileReader(_RecordingReader):
    """A recording opened for reading: ``meta.json`` and ``frames.jsonl`` are checked at once, each
    PNG when read (or all by ``validate()``, 16-bit grayscale of the intrinsics' size). Iterates
    :class:`DepthFrame` in metres."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        meta_path, meta = _load_meta(self.path, "depth-frame recording", "depth", COLOR_FORMAT, "colour")
        if meta.get("format") != FORMAT:
            raise FrameFileError(f"{meta_path}: format is {shown(meta.get('format'))}, this reader reads {FORMAT!r}")
        intrinsics = _check_intrinsics(meta.get("intrinsics"), str(meta_path))
        scale = _number(meta, "depth_scale", str(meta_path), positive=True)
        camera = _camera(meta, meta_path)
        dist = meta.get("distortion", {"model": "none", "coeffs": []})
        if (not isinstance(dist, dict) or not isinstance(dist.get("model"), str) or not isinstance(dist.get("coeffs"), list)
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in dist["coeffs"])):
            raise FrameFileError(f"{meta_path}: distortion must be {{model: name, coeffs: [numbers]}}, got {shown(dist)}")
        self.info = FrameRecordInfo(intrinsics, scale, camera, Distortion(dist["model"], tuple(float(c) for c in dist["coeffs"])),
                                    str(meta.get("created_utc", "")))
        self._read_entries()

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.info.intrinsics

    @property
    def depth_scale(self) -> float:
        return self.info.depth_scale

    def timestamp(self, i: int) -> float:
        return self._entries[i].timestamp

    def _check_png(self, i: int) -> Path:
        png, w, h, bits, colour = self._header(i)
        k = self.intrinsics
        if (w, h) != (k.width, k.height):
            raise FrameFileError(f"{png}: frame {i} is {w} x {h}, the intrinsics in {META} say {k.width} x {k.height}")
        if bits != 16 or colour != 0:
            raise FrameFileError(f"{png}: frame {i} must be a 16-bit grayscale PNG (bit depth {bits}, colour type {colour})")
        self._check_color_png(i)
        return png

    def has_color(self, i: int) -> bool:
        """Whether frame ``i`` was recorded with its colour."""
        self._png(i)  # the frame exists
        return self._entries[i].color_file is not None

    def _check_color_png(self, i: int) -> Path | None:
        """Frame ``i``'s colour PNG, its header checked (8-bit RGB of the depth's size); None: no colour."""
        name = self._entries[i].color_file
        if name is None:
            return None
        png, w, h, bits, colour = self._header(i, name)
        k = self.intrinsics
        if (w, h) != (k.width, k.height):
            raise FrameFileError(f"{png}: frame {i}'s colour is {w} x {h}, the depth's intrinsics in {META} say "
                                 f"{k.width} x {k.height}")
        if bits != 8 or colour != 2:
            raise FrameFileError(f"{png}: frame {i}'s colour must be an 8-bit RGB PNG (bit depth {bits}, colour type {colour})")
        return png

    def color(self, i: int) -> np.ndarray | None:
        """Frame ``i``'s colour (RGB uint8, aligned to its depth) as recorded; None: recorded without."""
        import cv2

        png = self._check_color_png(i)
        if png is None:
            return None
        bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
        k = self.intrinsics
        if bgr is None or bgr.shape != (k.height, k.width, 3):
            raise FrameFileError(f"{png}: frame {i}'s colour does not decode to an RGB {k.height} x {k.width} image")
        return np.ascontiguousarray(bgr[:, :, ::-1])

    def raw(self, i: int) -> np.ndarray:
        """Frame ``i``'s raw depth units (uint16, 0 = invalid), as recorded."""
        import cv2

        png = self._check_png(i)
        units = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
        if units is None or units.dtype != np.uint16 or units.shape != (self.intrinsics.height, self.intrinsics.width):
            raise FrameFileError(f"{png}: frame {i} does not decode to a uint16 "
                                 f"{self.intrinsics.height} x {self.intrinsics.width} image")
        return units

    def frame(self, i: int, color: bool = True) -> DepthFrame:
        """Frame ``i`` in metres, with its colour where it was recorded with one (``color`` False:
        depth only, as from a camera without colour)."""
        units = self.raw(i)
        e = self._entries[i]
        image = self.color(i) if color else None
        return DepthFrame(units_to_metres(units, self.depth_scale), self.intrinsics, e.timestamp, e.T_base_camera,
                          color=image, color_timestamp=e.color_timestamp if image is not None else None)


def read_frame_file(path: str | os.PathLike) -> list[DepthFrame]:
    """Every frame of a recording, in metres (the whole file checked)."""
    return list(FrameFileReader(path).validate())


class _RecordingCamera:
    """What both recording wrappers share: the wrapped camera's connection, closed together with
    the recording's writer, and the arm pose for each frame's line."""

    camera: Any
    writer: Any
    pose_of_tcp: Callable[[], np.ndarray | None] | None

    def close(self) -> None:
        try:
            self.camera.close()
        finally:
            if self.writer is not None:
                self.writer.close()

    @property
    def is_connected(self) -> bool:
        return self.camera.is_connected

    def _tcp(self) -> np.ndarray | None:
        return self.pose_of_tcp() if self.pose_of_tcp is not None else None


def _info_of(camera: Camera, camera_info: dict[str, Any] | None) -> dict[str, Any] | None:
    """The camera_info a recording's meta.json gets: the one given, else the camera's own (if any)."""
    return camera_info if camera_info is not None else camera.camera_info


class RecordingDepthCamera(_RecordingCamera, DepthCamera):
    """Passes another camera's frames on unchanged and appends each to a recording.

    ``writer`` is an open :class:`FrameFileWriter`; or use :meth:`to_path` when the recording's
    intrinsics are known only once the camera is connected (a real camera). ``pose_of_tcp``, when
    given, supplies the arm's T_base_tcp at each read for the frame's line. A camera that keeps
    ``last_units`` (the raw z16 image of its last read) in the recording's ``depth_scale`` is
    recorded from those units, exactly as it sent them. A frame's colour (an RGB-D camera's) is
    recorded beside its depth."""

    camera: DepthCamera

    def __init__(self, camera: DepthCamera, writer: FrameFileWriter | None = None,
                 pose_of_tcp: Callable[[], np.ndarray | None] | None = None,
                 make_writer: Callable[[DepthCamera], FrameFileWriter] | None = None):
        if writer is None and make_writer is None:
            raise ValueError("RecordingDepthCamera needs a writer (or use RecordingDepthCamera.to_path)")
        self.camera = camera
        self.writer = writer
        self.pose_of_tcp = pose_of_tcp
        self._make_writer = make_writer

    @classmethod
    def to_path(cls, camera: DepthCamera, path: str | os.PathLike, depth_scale: float | None = None,
                camera_info: dict[str, Any] | None = None,
                pose_of_tcp: Callable[[], np.ndarray | None] | None = None) -> "RecordingDepthCamera":
        """Record to the new directory ``path`` (refused now if it exists), created at connect from
        the camera's intrinsics and, where it has them, its ``depth_scale``, ``distortion`` and
        ``camera_info`` (arguments given here win)."""
        check_new_recording(path)

        def make(cam: DepthCamera) -> FrameFileWriter:
            scale = depth_scale if depth_scale is not None else cam.depth_scale
            if scale is None:
                raise FrameFileError(f"{path}: the camera reports no depth_scale; pass one")
            return FrameFileWriter(path, cam.intrinsics, scale, _info_of(cam, camera_info),
                                   cam.distortion or Distortion())

        return cls(camera, None, pose_of_tcp, make)

    def connect(self) -> None:
        self.camera.connect()
        if self.writer is None and self._make_writer is not None:
            try:
                self.writer = self._make_writer(self.camera)
            except Exception:
                self.camera.close()
                raise

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics

    def read(self) -> DepthFrame:
        if self.writer is None:
            raise NotConnectedError("the recording camera is not connected; call connect() first")
        frame = self.camera.read()
        tcp = self._tcp()
        raw = self.camera.last_units
        if raw is not None and self.camera.depth_scale == self.writer.depth_scale:
            self.writer.append_units(raw, 0, frame.timestamp, frame.T_base_camera, tcp, frame.color, frame.color_timestamp)
        else:
            self.writer.append(frame, tcp)
        return frame


# ---------------------------------------------------------------------------------------------
# Colour recordings (npmo-color-frames/1): the same layout, 8-bit RGB PNGs


@dataclass(frozen=True)
class ColorRecordInfo:
    """What a colour recording says about its camera."""

    width: int
    height: int
    intrinsics: CameraIntrinsics | None  # None: the camera reported none with its frames
    distortion: tuple[float, ...]  # OpenCV order (k1, k2, p1, p2[, k3]); () none
    camera: dict[str, Any]
    created_utc: str = ""


class ColorFrameWriter(_RecordingWriter):
    """Writes a new colour recording, one RGB uint8 frame at a time, flushed after each (the
    depth writer's rules, :class:`_RecordingWriter`: a new directory, meta.json first, each PNG
    renamed into place before its line is appended)."""

    _png_prefix = "color"

    def __init__(self, path: str | os.PathLike, width: int, height: int, intrinsics: CameraIntrinsics | None = None,
                 distortion: tuple[float, ...] = (), camera_info: dict[str, Any] | None = None, fsync: bool = False):
        self.path = Path(path)
        if not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in (width, height)):
            raise FrameFileError(f"{self.path}: width and height must be positive integers, got {shown(width)}, {shown(height)}")
        if intrinsics is not None:
            _check_intrinsics(_intrinsics_json(intrinsics), f"{self.path}")
            if (intrinsics.width, intrinsics.height) != (width, height):
                raise FrameFileError(f"{self.path}: intrinsics are {intrinsics.width} x {intrinsics.height}, "
                                     f"the frames {width} x {height}")
        self.width, self.height = int(width), int(height)
        self.intrinsics = intrinsics
        self.distortion = tuple(float(c) for c in distortion)
        self.fsync = fsync
        self._create({
            "format": COLOR_FORMAT,
            "kind": "color",
            "created_utc": _utc_now(),
            "camera": _camera_json(camera_info),
            "size": [self.width, self.height],
            "intrinsics": None if intrinsics is None else _intrinsics_json(intrinsics),
            "distortion": {"model": "opencv", "coeffs": list(self.distortion)},
            "pixels": "8-bit RGB PNG",
        })

    def append(self, frame: ColorFrame, T_base_tcp: np.ndarray | None = None) -> int:
        """Add one frame and return its index. Its intrinsics must be the recording's (a camera
        does not change them mid-recording; a change would make the playback lie)."""
        self._check_open()
        image = np.asarray(frame.image)
        if image.dtype != np.uint8 or image.shape != (self.height, self.width, 3):
            raise FrameFileError(f"{self.path}: frame {self.count} must be RGB uint8 {self.height} x {self.width} x 3, "
                                 f"got {image.dtype} {image.shape}")
        if frame.intrinsics != self.intrinsics or tuple(frame.distortion) != self.distortion:
            raise FrameFileError(f"{self.path}: frame {self.count}'s intrinsics or distortion differ from the recording's")
        bgr = np.ascontiguousarray(image[:, :, ::-1])  # OpenCV writes BGR as an RGB PNG
        return self._write_frame(bgr, frame.timestamp, frame.T_base_camera, T_base_tcp)


class ColorFrameReader(_RecordingReader):
    """A colour recording opened for reading (meta.json and frames.jsonl checked at once, each PNG
    when read, 8-bit RGB of the recording's size); iterates :class:`ColorFrame` with the recorded
    intrinsics, timestamps and poses."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        meta_path, meta = _load_meta(self.path, "colour recording", "colour", FORMAT, "depth")
        if meta.get("format") != COLOR_FORMAT or meta.get("kind") != "color":
            raise FrameFileError(f"{meta_path}: format is {shown(meta.get('format'))}, this reader reads {COLOR_FORMAT!r}")
        size = meta.get("size")
        if (not isinstance(size, list) or len(size) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
            raise FrameFileError(f"{meta_path}: size must be [width, height] in pixels, got {shown(size)}")
        k = meta.get("intrinsics")
        intrinsics = None if k is None else _check_intrinsics(k, str(meta_path))
        if intrinsics is not None and (intrinsics.width, intrinsics.height) != tuple(size):
            raise FrameFileError(f"{meta_path}: intrinsics are {intrinsics.width} x {intrinsics.height}, size {size}")
        dist = meta.get("distortion", {"model": "opencv", "coeffs": []})
        if (not isinstance(dist, dict) or dist.get("model") != "opencv" or not isinstance(dist.get("coeffs"), list)
                or len(dist["coeffs"]) not in (0, 4, 5, 8, 12, 14)
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in dist["coeffs"])):
            raise FrameFileError(f"{meta_path}: distortion must be {{model: opencv, coeffs: [0, 4, 5, 8, 12 or 14 "
                                 f"numbers]}}, got {shown(dist)}")
        camera = _camera(meta, meta_path)
        self.info = ColorRecordInfo(size[0], size[1], intrinsics, tuple(float(c) for c in dist["coeffs"]), camera,
                                    str(meta.get("created_utc", "")))
        self._read_entries()

    def _check_png(self, i: int) -> Path:
        png, w, h, bits, colour = self._header(i)
        if (w, h) != (self.info.width, self.info.height):
            raise FrameFileError(f"{png}: frame {i} is {w} x {h}, {META} says {self.info.width} x {self.info.height}")
        if bits != 8 or colour != 2:
            raise FrameFileError(f"{png}: frame {i} must be an 8-bit RGB PNG (bit depth {bits}, colour type {colour})")
        return png

    def frame(self, i: int) -> ColorFrame:
        import cv2

        png = self._check_png(i)
        bgr = cv2.imread(str(png), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape != (self.info.height, self.info.width, 3):
            raise FrameFileError(f"{png}: frame {i} does not decode to an RGB {self.info.height} x {self.info.width} image")
        e = self._entries[i]
        return ColorFrame(np.ascontiguousarray(bgr[:, :, ::-1]), e.timestamp, self.info.intrinsics, self.info.distortion,
                          e.T_base_camera)


class RecordingColorCamera(_RecordingCamera, ColorCamera):
    """Passes another colour camera's frames on unchanged and appends each to a new colour
    recording at ``path``, created at the first frame (a :class:`ColorCamera` tells its size and
    intrinsics only with its frames). ``pose_of_tcp``, when given, supplies T_base_tcp for each line."""

    def __init__(self, camera: ColorCamera, path: str | os.PathLike, camera_info: dict[str, Any] | None = None,
                 pose_of_tcp: Callable[[], np.ndarray | None] | None = None):
        check_new_recording(path)
        self.camera, self.path = camera, Path(path)
        self._camera_info = camera_info
        self.pose_of_tcp = pose_of_tcp
        self.writer: ColorFrameWriter | None = None

    @property
    def camera_info(self) -> dict[str, Any] | None:
        """The camera_info given for the recording (the wrapped camera's own is read at the first frame)."""
        return self._camera_info

    def connect(self) -> None:
        self.camera.connect()

    def read(self) -> ColorFrame:
        frame = self.camera.read()
        if self.writer is None:
            h, w = frame.image.shape[:2]
            self.writer = ColorFrameWriter(self.path, w, h, frame.intrinsics, frame.distortion,
                                           _info_of(self.camera, self._camera_info))
        self.writer.append(frame, self._tcp())
        return frame
