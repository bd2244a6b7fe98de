"""Point clouds from files: ``.ply``, ``.pcd``, ``.npy`` and ``.npz``.

``read_cloud`` gives the x, y, z of every point, in metres and in the file's own frame, as an
(N, 3) float64 array; colours, normals and other fields are left out. A file that cannot give
at least one point raises ``CloudFileError`` naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


class CloudFileError(ValueError):
    """A cloud file that is missing, of an unknown kind, unreadable or without points."""


def read_cloud(path: str | Path) -> np.ndarray:
    """The points (N, 3) float64 of the cloud file ``path`` (metres, the file's frame; N >= 1;
    non-finite points are kept, the planner drops them). Raises ``CloudFileError``."""
    path = Path(path)
    if not path.exists():
        raise CloudFileError(f"{path}: no such file")
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        kinds = ", ".join(READERS)
        raise CloudFileError(f"{path}: unknown cloud file type {path.suffix!r} (reads {kinds})")
    try:
        points = reader(path)
    except CloudFileError as err:
        raise CloudFileError(f"{path}: {err}") from err
    # each library raises its own exception types (and UnicodeDecodeError, struct.error) on a
    # corrupt or truncated file
    except Exception as err:
        raise CloudFileError(
            f"{path}: not a readable {path.suffix} file ({type(err).__name__}: {err})"
        ) from err
    if not len(points):
        raise CloudFileError(f"{path}: the file has no points")
    return points


def _ply(path: Path) -> np.ndarray:
    from plyfile import PlyData

    ply = PlyData.read(str(path))
    if "vertex" not in ply:
        raise CloudFileError("no vertex element")
    return _fields(ply["vertex"].data, ply["vertex"].data.dtype.names or ())


def _pcd(path: Path) -> np.ndarray:
    from pypcd4 import PointCloud

    cloud = PointCloud.from_path(path)
    if not set("xyz") <= set(cloud.fields):
        raise CloudFileError(f"no x, y, z fields (fields: {', '.join(cloud.fields)})")
    return np.asarray(cloud.numpy(("x", "y", "z")), dtype=np.float64).reshape(-1, 3)


def _npy(path: Path) -> np.ndarray:
    return _xyz_columns(np.load(path, allow_pickle=False))


def _npz(path: Path) -> np.ndarray:
    with np.load(path, allow_pickle=False) as arrays:
        names = list(arrays.keys())
        if "points" in names:
            return _xyz_columns(arrays["points"])
        if len(names) != 1:
            raise CloudFileError(f"no 'points' array and not one array (arrays: {names})")
        return _xyz_columns(arrays[names[0]])


def _fields(data: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """x, y, z columns (N, 3) of a structured array."""
    if not set("xyz") <= set(names):
        raise CloudFileError(f"no x, y, z fields (fields: {', '.join(names)})")
    return np.stack([np.asarray(data[n], dtype=np.float64) for n in "xyz"], axis=1)


def _xyz_columns(array: np.ndarray) -> np.ndarray:
    """The first three columns (N, 3) of an (N, >= 3) numeric array."""
    if array.ndim != 2 or array.shape[1] < 3 or not np.issubdtype(array.dtype, np.number):
        raise CloudFileError(f"needs an (N, 3) numeric array, got {array.dtype} {array.shape}")
    return np.asarray(array[:, :3], dtype=np.float64)


READERS = {".ply": _ply, ".pcd": _pcd, ".npy": _npy, ".npz": _npz}
