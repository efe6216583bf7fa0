"""What every scan-file format shares: the entry a reader returns, the error it raises, and the renaming
of other tools' per-point field names (intensity, colour) to ours."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

SUPPORTED_EXTENSIONS = (".e57", ".las", ".laz", ".ply", ".pcd", ".ptx")


class ScanFileError(Exception):
    """A scan file that cannot be read or written (truncated, corrupt, unsupported)."""


@dataclass
class ScanFileEntry:
    points: np.ndarray  # (N, 3) float64, scan frame
    attributes: dict[str, np.ndarray] = field(default_factory=dict)
    pose: np.ndarray | None = None  # 4x4 T_file_scan prior, or None
    name: str = ""
    grid_shape: tuple[int, int] | None = None  # (rows, cols) when the file is organised

    def __len__(self) -> int:
        return int(self.points.shape[0])


#: per-point field names of other tools -> ours (CloudCompare's PLY "scalar_Intensity", PCL's "rgb", ...)
INTENSITY_ALIASES = ("scalar_Intensity", "scalar_intensity", "Intensity", "intensities", "i")
COLOUR_ALIASES = {
    "r": "red",
    "g": "green",
    "b": "blue",
    "diffuse_red": "red",
    "diffuse_green": "green",
    "diffuse_blue": "blue",
    "Red": "red",
    "Green": "green",
    "Blue": "blue",
}


def common_names(attrs: dict) -> None:
    """Rename (in place) the intensity and colour fields of other tools to ``intensity`` and
    ``red``/``green``/``blue`` (uint8; 16-bit colour scaled), and unpack a PCL ``rgb``/``rgba`` (packed in a
    float32 or uint32). A PLY/PCD ``r`` is a colour only with ``g`` and ``b`` beside it."""
    if "intensity" not in attrs:
        for k in INTENSITY_ALIASES:
            if k in attrs:
                attrs["intensity"] = np.asarray(attrs.pop(k), np.float32)
                break
    if not all(c in attrs for c in ("red", "green", "blue")):
        if all(k in attrs for k in ("r", "g", "b")) or any(k in attrs for k in ("diffuse_red", "Red")):
            for k, v in list(COLOUR_ALIASES.items()):
                if k in attrs and v not in attrs:
                    attrs[v] = attrs.pop(k)
    packed = next((k for k in ("rgb", "rgba") if k in attrs and np.asarray(attrs[k]).dtype.itemsize == 4), None)
    if packed is not None and "red" not in attrs:
        u = np.ascontiguousarray(attrs.pop(packed)).view(np.uint32)
        attrs["red"], attrs["green"], attrs["blue"] = (((u >> s) & 0xFF).astype(np.uint8) for s in (16, 8, 0))
    if all(c in attrs for c in ("red", "green", "blue")):
        cols = [np.asarray(attrs[c]) for c in ("red", "green", "blue")]
        deep = any(c.dtype.itemsize > 1 and c.size and float(c.max()) > 255 for c in cols)
        for c, v in zip(("red", "green", "blue"), cols):
            attrs[c] = (np.round(v.astype(np.float64) / 257.0) if deep else v).astype(np.uint8)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])
