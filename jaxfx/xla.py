"""XLA compile options for compute-bound jaxfx programs on CPU (measured, not assumed).

XLA:CPU vectorises for 256-bit registers by default. On this project's AVX-512 machine, compiling
for 512-bit vectors (``xla_cpu_prefer_vector_width=512``) made the compute-bound programs faster
and the memory- or gather-bound ones slower (``scripts/bench.py --quick`` each way, and
interleaved A/B runs of the SSAO estimators and the ray tracer):

* faster: the SSAO estimators 1.1-1.7x (gtao 45 -> 32 ms, hbao 49-59 -> 35-40 ms at 960x540),
  ground-truth AO 1.5x (256x256, 64 spp, interleaved; 1.5-4x at 128x128 in the quick run),
  the exact distance transform 1.2-1.7x at 256-512 px (unchanged at 1024x1024), the bilateral blur
  with normals 1.3x;
* slower: texture sampling at random uv 1.4-1.7x, 9-tap blurs 1.2-1.5x, SDF decals 1.2x.

So jaxfx compiles its own jitted compute-bound entry points (the ray tracer, the distance
transform) with :data:`COMPUTE_OPTIONS`, and leaves everything else at XLA's default. The
effects are plain traceable functions: when you ``jit`` an SSAO-heavy program of your own,
pass the options yourself (``jax.jit(f, compiler_options=COMPUTE_OPTIONS)``) or use
:func:`compute_jit`. On CPUs without AVX-512 the preference is capped at what the CPU has;
accelerator backends ignore it. JAX takes options only on the outermost ``jit``: a
:func:`compute_jit` function called inside another ``jit`` or under ``grad`` is compiled as part
of that program, with its options (under ``vmap`` alone it keeps its own).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax

__all__ = ["COMPUTE_OPTIONS", "compute_jit"]

COMPUTE_OPTIONS: dict[str, Any] = {"xla_cpu_prefer_vector_width": 512}


def compute_jit(fun: Callable[..., Any] | None = None, /, **jit_kwargs: Any) -> Any:
    """``jax.jit`` with :data:`COMPUTE_OPTIONS` (under any ``compiler_options`` you pass).

    ``compute_jit(f, static_argnames=...)`` returns the jitted ``f``; without ``f`` it is a
    decorator: ``@compute_jit(static_argnames=("samples",))``. Every other keyword goes to
    :func:`jax.jit` unchanged. Called while another ``jit`` or ``grad`` traces (where JAX
    refuses nested compiler options), it is the plain ``jax.jit`` of ``f``.
    Example: ``v = compute_jit(lambda g: ssao(g, cam, estimator="gtao"))(gbuffer)``.
    """
    options = {**COMPUTE_OPTIONS, **(jit_kwargs.pop("compiler_options", None) or {})}
    if fun is None:
        return functools.partial(compute_jit, compiler_options=options, **jit_kwargs)
    if not callable(fun):
        raise TypeError(f"compute_jit: fun must be callable, got {type(fun).__name__}")
    top = jax.jit(fun, compiler_options=options, **jit_kwargs)
    nested = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def call(*args: Any, **kwargs: Any) -> Any:
        try:
            return top(*args, **kwargs)
        except ValueError as err:  # raised while tracing, before anything ran
            if "compiler_options" not in str(err) or "top-level" not in str(err):
                raise
            return nested(*args, **kwargs)

    return call
