"""jaxfx.io: atomic writes, PNG and npz round trips."""

import numpy as np
import pytest

from jaxfx import io


def test_png_round_trip(tmp_path):
    img = np.linspace(0, 1, 48, dtype=np.float32).reshape(4, 4, 3)
    path = io.write_png(tmp_path / "sub" / "a.png", img)
    back = io.read_image(path)
    np.testing.assert_allclose(back, img, atol=0.5 / 255 + 1e-7)
    grey = io.write_png(tmp_path / "g.png", np.array([[np.nan, np.inf], [-1.0, 0.5]]))
    np.testing.assert_array_equal(io.read_image(grey), np.array([[0, 255], [0, 128]], np.float32) / 255)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.png", "sub"]  # no temporary left


def test_npz_round_trip(tmp_path):
    arrays = {"depth": np.ones((2, 3), np.float32), "ids": np.arange(6).reshape(2, 3)}
    back = io.read_npz(io.write_npz(tmp_path / "b.npz", **arrays))
    assert set(back) == set(arrays)
    for k in arrays:
        np.testing.assert_array_equal(back[k], arrays[k])


def test_failed_write_leaves_nothing(tmp_path):
    def boom(f):
        f.write(b"partial")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        io.atomic_write(tmp_path / "c.bin", boom)
    assert list(tmp_path.iterdir()) == []


def test_bad_image_shape(tmp_path):
    with pytest.raises(ValueError, match="write_png: image must be"):
        io.write_png(tmp_path / "x.png", np.zeros((2, 2, 2)))
