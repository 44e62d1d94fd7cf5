"""Text as a high-resolution mask, rasterized with Pillow's FreeType support (a leaf module).

    mask = text_mask("jaxfx", height=128)                  # (H, W) bool, True inside the glyphs
    tex = jaxfx.effects.sdf.encode(mask, (32, 80), spread=4)  # its SDF texture

The font is Pillow's built-in scalable font (``PIL.ImageFont.load_default(size)``, a FreeType
font from Pillow 10.1) unless a TrueType/OpenType file is given. Any printable text works,
in whatever the font covers. The mask is what :func:`jaxfx.effects.sdf.encode` turns into a
distance field: rasterize large (``height`` 128 or more) and encode small.

Pillow is needed only here (the ``text`` extra); the rest of jaxfx imports it lazily too.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

__all__ = ["text_mask", "load_font"]


def _pillow(fn: str):
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError(f"{fn}: text needs Pillow (pip install 'jaxfx[text]' or pip install pillow)") from e
    return Image, ImageDraw, ImageFont


def load_font(size: int, *, font: str | os.PathLike | None = None) -> Any:
    """A Pillow FreeType font of ``size`` pixels (em size).

    Args:
      size: font size in pixels (an int >= 4).
      font: a TrueType/OpenType file, or None for Pillow's built-in scalable font.

    Returns:
      PIL.ImageFont.FreeTypeFont: the font.

    Raises:
      ValueError: ``size`` is not an int >= 4, the file cannot be read as a font, or this
        Pillow has no scalable built-in font (before 10.1; then pass ``font``).
      ImportError: Pillow is not installed.
    """
    fn = "load_font"
    if isinstance(size, bool) or not isinstance(size, int) or size < 4:
        raise ValueError(f"{fn}: size must be an int >= 4 (pixels), got {size!r}")
    _, _, ImageFont = _pillow(fn)
    if font is not None:
        try:
            return ImageFont.truetype(os.fspath(font), size)
        except OSError as e:
            raise ValueError(f"{fn}: font {os.fspath(font)!r} cannot be read as a TrueType/OpenType font: {e}") from e
    f = ImageFont.load_default(size)
    if not isinstance(f, ImageFont.FreeTypeFont):
        raise ValueError(f"{fn}: this Pillow has no scalable built-in font (needs Pillow >= 10.1); pass font=PATH")
    return f


def text_mask(
    text: str,
    *,
    height: int = 128,
    font: str | os.PathLike | None = None,
    padding: float = 0.1,
    aspect: float | None = None,
) -> np.ndarray:
    """Rasterize ``text`` (one line) to a binary mask, True inside the glyphs.

    The text is drawn with a font of ``height`` pixels (:func:`load_font`), cropped to its
    ink box and padded by ``padding`` times the mask height on every side. With ``aspect``
    (width / height of the target, e.g. a decal's ``size[0] / size[1]``) the mask is widened
    or heightened around the centred text to that aspect, so a decal stretched to its size
    shows undistorted glyphs.

    Args:
      text: printable text, at least one visible character.
      height: font size in pixels (>= 4); the mask is about this tall plus the padding.
      font: a TrueType/OpenType file, or None for Pillow's built-in font.
      padding: margin as a fraction of the ink height (>= 0), room for outlines and glows.
      aspect: target width / height (> 0), or None to keep the text's own aspect.

    Returns:
      np.ndarray: ``(H, W)`` bool mask (row 0 at the top).

    Raises:
      ValueError: empty or invisible text (whitespace only), a non-str, bad sizes.
      ImportError: Pillow is not installed.
    """
    fn = "text_mask"
    if not isinstance(text, str):
        raise ValueError(f"{fn}: text must be a str, got {type(text).__name__}")
    if not text.strip() or not text.isprintable():
        raise ValueError(f"{fn}: text must hold printable characters and at least one visible one, got {text!r}")
    if not (isinstance(padding, (int, float)) and np.isfinite(padding) and padding >= 0):
        raise ValueError(f"{fn}: padding must be a finite number >= 0, got {padding!r}")
    if aspect is not None and not (isinstance(aspect, (int, float)) and np.isfinite(aspect) and aspect > 0):
        raise ValueError(f"{fn}: aspect must be a finite number > 0 or None, got {aspect!r}")
    Image, ImageDraw, _ = _pillow(fn)
    f = load_font(height, font=font)
    left, top, right, bottom = f.getbbox(text)
    w, h = max(1, right - left), max(1, bottom - top)
    img = Image.new("L", (w, h), 0)
    ImageDraw.Draw(img).text((-left, -top), text, font=f, fill=255)
    ink = np.asarray(img) >= 128
    if not ink.any():
        raise ValueError(f"{fn}: the font draws no ink for {text!r}")
    rows, cols = np.nonzero(ink)
    ink = ink[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
    h, w = ink.shape
    pad = int(np.ceil(padding * h))
    out_h, out_w = h + 2 * pad, w + 2 * pad
    if aspect is not None:
        if out_w / out_h < aspect:
            out_w = int(np.ceil(out_h * aspect))
        else:
            out_h = int(np.ceil(out_w / aspect))
    out = np.zeros((out_h, out_w), bool)
    r0, c0 = (out_h - h) // 2, (out_w - w) // 2
    out[r0 : r0 + h, c0 : c0 + w] = ink
    return out
