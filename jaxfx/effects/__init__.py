"""Screen-space effects, one module (or package) per effect, each a functional core plus its
parameter ``equinox.Module``:

* :mod:`jaxfx.effects.blur` - Gaussian kernels, separable filtering, linear-sampling tap plans.
* :mod:`jaxfx.effects.bilateral` - depth/normal-aware cross-bilateral blur, joint upsampling.
* :mod:`jaxfx.effects.ssao` - SSAO estimators (crytek, hemisphere, sao, hbao, gtao), falloffs.
* :mod:`jaxfx.effects.sdf` - SDF encoding, alpha-tested rendering and effects, decals.
* :mod:`jaxfx.effects.paramfile` - SSAO and denoiser parameters as JSON, in units of the reach.
"""

from jaxfx.effects import bilateral, blur, paramfile, sdf, ssao

__all__ = ["bilateral", "blur", "paramfile", "sdf", "ssao"]
