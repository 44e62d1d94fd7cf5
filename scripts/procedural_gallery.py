"""A contact sheet of the procedural fit scenes: ray-traced AO of ``random:A`` .. ``random:B``.

Each tile is the ground truth the fit scores against (:func:`jaxfx.fit.prepare_scenes`: ray-traced
AO bounded at the scene's reach, 0.15 x its median depth), sky grey, the scene's name in its
corner when Pillow is installed. Writes ``docs/images/procedural_scenes.png`` by default.

Usage::

    PYTHONPATH=$PWD python scripts/procedural_gallery.py            # random:0-23, 96 px tiles

Options: ``--scenes`` (default ``random:0-23``), ``--size`` (tile pixels, 96), ``--samples``
(rays per pixel, 64), ``--columns`` (8), ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from jaxfx.fit import prepare_scenes  # noqa: E402
from jaxfx.io import write_png  # noqa: E402


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    """``tile`` (H, W) with ``text`` drawn in its top-left corner (unchanged without Pillow)."""
    try:
        from PIL import Image, ImageDraw
    except ImportError:
        return tile
    img = Image.fromarray((np.clip(tile, 0, 1) * 255).astype(np.uint8))
    ImageDraw.Draw(img).text((2, 1), text, fill=0)
    return np.asarray(img, np.float64) / 255.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="+", default=["random:0-23"])
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--columns", type=int, default=8)
    ap.add_argument("--out", default=str(ROOT / "docs" / "images" / "procedural_scenes.png"))
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    # the fit's own preparation: its reach rule, its ground truth, no border band left out
    scenes = prepare_scenes(a.scenes, size=(a.size, a.size), gt_samples=a.samples, border=0)
    tiles = [_label(np.where(s.valid, np.asarray(s.frame.gt, np.float64), 0.35), s.name) for s in scenes]
    names = [s.name for s in scenes]
    rows = -(-len(tiles) // a.columns)
    blank = np.ones((a.size, a.size))
    tiles += [blank] * (rows * a.columns - len(tiles))
    sheet = np.concatenate(
        [np.concatenate(tiles[r * a.columns : (r + 1) * a.columns], axis=1) for r in range(rows)], axis=0
    )
    write_png(Path(a.out), sheet)
    print(f"wrote {a.out} ({len(names)} scenes, {time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
