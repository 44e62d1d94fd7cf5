"""Signed distance fields: SDF encoding and alpha-tested magnification of decals and text
(Green 2007; the long story, conventions and references: docs/sdf.md and
docs/references.md#signed-distance-fields).

One module per concern, every public name re-exported here:

* :mod:`jaxfx.effects.sdf.art` - vector shapes (:class:`Circle`, :class:`Polygon`), their exact
  signed and MSDF distances, rasterization, built-in glyph-like art.
* :mod:`jaxfx.effects.sdf.encode` - SDF textures from masks, coverage and shapes; decoding.
* :mod:`jaxfx.effects.sdf.render` - alpha-tested rendering with AA and effects, "over".
* :mod:`jaxfx.effects.sdf.decal` - decals placed on a surface's uv.
* the exact distance transforms, from :mod:`jaxfx.distance`.

Conventions: masks are ``(H, W)`` bool, ``True`` inside; signed distances are positive
inside; vector art lives in art space ``[0, 1]^2`` (``x`` along columns, ``y`` down rows,
as uv); :func:`render` and :func:`decal` return premultiplied RGBA ``(..., 4)``. Every
function accepts float16 and bfloat16, computes in float32 and returns the input dtype
(docs/design.md#conventions).
"""

from jaxfx.distance import distance_transform, feature_transform, signed_distance
from jaxfx.effects.sdf.art import (
    GLYPHS,
    Circle,
    Polygon,
    corners,
    glyph,
    median3,
    msdf_distance,
    rasterize,
    shape_distance,
)
from jaxfx.effects.sdf.decal import decal, decal_transform
from jaxfx.effects.sdf.encode import decode, encode, encode_coverage, encode_shapes
from jaxfx.effects.sdf.render import LAYERS, SDFStyle, effect_reach, over, render, style_layers

__all__ = [
    "distance_transform",
    "signed_distance",
    "feature_transform",
    "Circle",
    "Polygon",
    "GLYPHS",
    "glyph",
    "corners",
    "shape_distance",
    "msdf_distance",
    "rasterize",
    "encode",
    "encode_coverage",
    "encode_shapes",
    "decode",
    "SDFStyle",
    "LAYERS",
    "style_layers",
    "effect_reach",
    "render",
    "decal_transform",
    "decal",
    "over",
    "median3",
]
