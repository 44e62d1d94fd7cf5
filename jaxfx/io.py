"""Image and buffer files, through imageio and numpy.

Every write goes to a temporary file in the destination folder and is renamed into place,
so a failed run never leaves a truncated file behind.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["atomic_write", "write_png", "read_image", "write_npz", "read_npz", "to_uint8", "output_folder_problem"]


def atomic_write(path: str | os.PathLike, write: Callable[[Any], None], *, suffix: str = "") -> Path:
    """Call ``write(file_object)`` on a temporary file beside ``path``, then rename it to ``path``.

    The parent folder is created if needed. Returns the final path.

    Args:
      path: the destination file; write: called with the open binary file object;
      suffix: of the temporary file (default the path's).
    Returns:
      The final path.
    Raises:
      OSError: the folder cannot be created or written (no file is left behind).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix, dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def to_uint8(image: Any, *, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Map values in ``[lo, hi]`` to uint8 (clipped; NaN becomes 0). (H, W) or (H, W, C).

    Args:
      image: (H, W) or (H, W, C) numbers; lo, hi: the range mapped to 0 and 255.
    Returns:
      A uint8 numpy array of the image's shape.
    Raises:
      ValueError: ``hi <= lo``.
    """
    x = np.asarray(image, dtype=np.float64)
    if hi <= lo:
        raise ValueError(f"to_uint8: hi must be > lo, got lo={lo}, hi={hi}")
    x = np.nan_to_num((x - lo) / (hi - lo), nan=0.0, posinf=1.0, neginf=0.0)
    return np.round(np.clip(x, 0.0, 1.0) * 255.0).astype(np.uint8)


def write_png(path: str | os.PathLike, image: Any, *, lo: float = 0.0, hi: float = 1.0) -> Path:
    """Write a float image (H, W), (H, W, 3) or (H, W, 4) with values in ``[lo, hi]`` as 8-bit
    PNG (uint8 input is written as is). Atomic.

    Args:
      path: the .png file; image: (H, W), (H, W, 1|3|4); lo, hi: as :func:`to_uint8`.
    Returns:
      The final path.
    Raises:
      ValueError: another shape; OSError: the file cannot be written.
    """
    import imageio.v3 as iio

    arr = np.asarray(image)
    if arr.ndim not in (2, 3) or (arr.ndim == 3 and arr.shape[-1] not in (1, 3, 4)):
        raise ValueError(f"write_png: image must be (H, W) or (H, W, 1|3|4), got shape {arr.shape}")
    if arr.dtype != np.uint8:
        arr = to_uint8(arr, lo=lo, hi=hi)
    if arr.ndim == 3 and arr.shape[-1] == 1:
        arr = arr[..., 0]
    return atomic_write(path, lambda f: iio.imwrite(f, arr, extension=".png"), suffix=".png")


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as float32 in [0, 1] ((H, W) grey or (H, W, C)).

    Args:
      path: an image file imageio can read.
    Returns:
      (H, W) or (H, W, C) float32 numpy array.
    Raises:
      OSError: the file cannot be read.
    """
    import warnings

    import imageio.v3 as iio

    p = Path(path)
    data = p.read_bytes()  # imageio, trying its plugins in turn on a file none reads, leaves files open
    with warnings.catch_warnings():  # and some of those plugins are deprecated
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            arr = np.asarray(iio.imread(data, extension=p.suffix or None))
        except Exception as e:  # imageio's plugins raise many kinds of errors on a bad file
            raise OSError(f"read_image: {p} is not an image imageio can read ({e})") from e
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    if arr.dtype == np.uint16:
        return arr.astype(np.float32) / 65535.0
    return arr.astype(np.float32)


def write_npz(path: str | os.PathLike, **arrays: Any) -> Path:
    """Write named arrays to an uncompressed ``.npz`` file. Atomic.

    Args:
      path: the .npz file; **arrays: name -> array (any shape).
    Returns:
      The final path.
    Raises:
      OSError: the file cannot be written.
    """
    host = {k: np.asarray(v) for k, v in arrays.items()}
    return atomic_write(path, lambda f: np.savez(f, **host), suffix=".npz")


def read_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read every array of an ``.npz`` file into a dict.

    Args:
      path: the .npz file.
    Returns:
      A dict of name -> numpy array (each its stored shape).
    Raises:
      OSError: the file cannot be read.
    """
    with np.load(Path(path)) as data:
        out = {k: data[k] for k in data.files}
    for k, v in out.items():
        if not isinstance(v, np.ndarray):  # numpy hands back the raw bytes of a non-.npy member
            raise OSError(f"read_npz: {path}: member {k!r} is not a .npy array")
    return out


def output_folder_problem(out: str | os.PathLike) -> str | None:
    """Why ``out`` cannot be (or become) a writable folder, or None when it can: checked
    before a long run, so that a command does not fail at the end over its output folder.

    Args:
      out: the folder (it may not exist yet; its parents are created on writing).
    Returns:
      None, or what is wrong as a phrase to follow the path in a message (``"is a file, not a
      folder"``, ``"is under /x/y, which is a file"``, ``"/x is not writable"``).
    Raises:
      Nothing of its own: a problem is the returned phrase (``os.access`` decides writability).
    """
    path = Path(out).absolute()
    if path.exists() and not path.is_dir():
        return "is a file, not a folder"
    probe = path
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        return f"is under {probe}, which is a file"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"{probe} is not writable"
    return None
