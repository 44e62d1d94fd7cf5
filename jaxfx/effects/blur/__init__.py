"""Gaussian kernels, separable filtering and linear-sampling tap plans (docs/references.md#gaussian-blur).

Conventions, stated once:

* Images are ``(H, W)`` or ``(H, W, C)``, floating point, channels last; the output has the
  input's shape and dtype. Kernels are 1D arrays of odd length ``2r + 1`` (``r`` = radius in
  pixels), cast to the image dtype.
* Filtering is *correlation*, as :func:`scipy.ndimage.correlate1d`:
  ``out[i] = sum_k w[k + r] x[i + k]`` for ``k = -r..r`` (the same as convolution for the
  symmetric Gaussian). :func:`separable` is the X pass (along columns) followed by the
  Y pass (along rows), as the two-pass shader does. (Inside, the Y pass runs first wherever
  the two orders are the same operation, i.e. every border except ``constant`` with a
  non-zero ``cval``: results differ from X-then-Y by float rounding only.)
* Border modes (``border=``), scipy's names first, default ``"reflect"`` (scipy's default):

  ========================  =======================================  =====================
  name                      extension of ``a b c d``                 same as
  ========================  =======================================  =====================
  ``reflect``               ``c b a | a b c d | d c b``              GL MIRRORED_REPEAT
  ``mirror``                ``d c b | a b c d | c b a``              OpenCV BORDER_REFLECT_101
  ``nearest``               ``a a a | a b c d | d d d``              GL CLAMP_TO_EDGE
  ``wrap``                  ``b c d | a b c d | a b c``              GL REPEAT
  ``constant``              ``k k k | a b c d | k k k`` (``cval``)   GL CLAMP_TO_BORDER
  ========================  =======================================  =====================

  GL aliases are accepted under their *own* names: ``mirrored_repeat`` (= ``reflect``),
  ``repeat`` (= ``wrap``), ``clamp_to_edge`` and ``clamp`` (= ``nearest``),
  ``clamp_to_border`` and ``border`` (= ``constant``). Note the clash this avoids:
  :mod:`jaxfx.texture` calls GL MIRRORED_REPEAT ``"mirror"``, while here ``"mirror"`` keeps
  scipy's meaning (the edge pixel is *not* repeated). Kernels longer than the image keep
  extending periodically, as scipy does.

Modules: :mod:`~jaxfx.effects.blur.kernels` (:func:`gaussian_kernel`, :func:`default_radius`),
:mod:`~jaxfx.effects.blur.filters` (:func:`separable`, :func:`gaussian`),
:mod:`~jaxfx.effects.blur.linear` (:func:`linear_taps`, :func:`separable_linear`),
:mod:`~jaxfx.effects.blur.downsampled` (:func:`gaussian_downsampled`); the shared stencil and
its fusion control are package-private (docs/performance.md#separable-filters-and-fusion).
"""

from __future__ import annotations

from jaxfx.effects.blur._kernels import GAUSSIAN_METHODS
from jaxfx.effects.blur._stencil import BORDERS
from jaxfx.effects.blur._stencil import GL_ALIASES as GL_ALIASES  # scipy names of the GL aliases (not in __all__)
from jaxfx.effects.blur._stencil import SCIPY_BORDERS as SCIPY_BORDERS  # (not in __all__, as before the split)
from jaxfx.effects.blur.downsampled import gaussian_downsampled
from jaxfx.effects.blur.filters import gaussian, separable
from jaxfx.effects.blur.kernels import default_radius, gaussian_kernel
from jaxfx.effects.blur.linear import linear_taps, separable_linear

__all__ = [
    "BORDERS",
    "GAUSSIAN_METHODS",
    "default_radius",
    "gaussian_kernel",
    "separable",
    "gaussian",
    "linear_taps",
    "separable_linear",
    "gaussian_downsampled",
]
