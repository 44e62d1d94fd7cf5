"""jaxfx: screen-space rendering effects as pure, jit-compiled, differentiable JAX functions."""

__version__ = "0.1.0"
