"""Screen-space effects, one module per effect, each a functional core plus its parameter
``equinox.Module``:

* :mod:`jaxfx.effects.blur` - Gaussian kernels, separable filtering, linear-sampling tap plans.
* :mod:`jaxfx.effects.bilateral` - depth/normal-aware cross-bilateral blur, joint upsampling.
* :mod:`jaxfx.effects.ssao` - SSAO estimators (crytek, hemisphere, sao, hbao, gtao), falloffs.
* :mod:`jaxfx.effects.sdf` - exact distance transform, SDF encoding, alpha-tested rendering.
"""

from jaxfx.effects import bilateral, blur, sdf, ssao

__all__ = ["bilateral", "blur", "sdf", "ssao"]
