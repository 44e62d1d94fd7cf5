"""XLA compile options for compute-bound jaxfx programs on CPU, chosen from the CPU's features.

XLA:CPU vectorises for 256-bit registers by default. Compiling for 512-bit vectors
(``xla_cpu_prefer_vector_width=512``) pays only on CPUs with AVX-512: there it made the
compute-bound programs (the SSAO estimators, ground-truth AO, the exact distance transform, the
bilateral blur with normals) faster and the memory- or gather-bound ones (texture sampling at
random uv, short blurs, SDF decals) slower; on an AVX2-only CPU it made even SSAO slower. The
measurements and the script that takes them are in docs/performance.md#cpu-features.

So :func:`compute_options` reads the CPU's features (:func:`cpu_info`, from ``/proc/cpuinfo``
on Linux) and asks for 512-bit vectors only where ``avx512f`` is present; elsewhere it asks for
nothing. :data:`COMPUTE_OPTIONS` holds its result for this machine. jaxfx compiles its own
jitted compute-bound entry points (the ray tracer, the distance transform) and the pipeline's
programs (``pipeline.render_batch``, ``pipeline.evaluate_scene``; the whole frame, texture and
decal passes included, measured 1.18x faster with them) with these options and leaves
everything else at XLA's default. The effects are plain traceable functions: when you
``jit`` an SSAO-heavy program of your own (or ``pipeline.render_frame``), pass the options yourself
(``jax.jit(f, compiler_options=compute_options())``) or use :func:`compute_jit`. Accelerator
backends ignore them. JAX takes options only on the outermost ``jit``: a :func:`compute_jit`
function called inside another ``jit`` or under ``grad`` is compiled as part of that program,
with its options (under ``vmap`` alone it keeps its own).
"""

from __future__ import annotations

import functools
import os
import platform
from collections.abc import Callable
from typing import Any

import jax

__all__ = ["COMPUTE_OPTIONS", "compute_jit", "compute_options", "cpu_info", "vector_width"]

# the flags that decide the vector width, widest first
_VECTOR_FLAGS = (("avx512f", 512), ("avx2", 256), ("avx", 256), ("sse2", 128), ("asimd", 128), ("neon", 128))
_SUMMARY_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni", "asimd", "sve")


def _parse_cpuinfo(text: str) -> dict[str, Any]:
    """Model, identity, logical core count and the flag set from the text of ``/proc/cpuinfo``."""
    model, flags, cores, ident = "", set(), 0, {}
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip().lower(), value.strip()
        if key == "processor":
            cores += 1
        elif key in ("model name", "cpu model", "hardware") and not model:
            model = value
        elif key in ("flags", "features") and not flags:
            flags = set(value.split())
        elif key in ("vendor_id", "cpu family", "model") and key not in ident:
            ident[key] = value
    return {"model": model, "cores": cores, "flags": flags, "cpu_id": _cpu_id(ident)}


def _cpu_id(ident: dict[str, str]) -> str:
    """``"AuthenticAMD family 26 model 2"`` from x86 ``/proc/cpuinfo`` fields, or ``""``: the
    model name alone ("AMD EPYC") does not say which core generation a VM runs on, and the
    generation decides how XLA's code runs (e.g. LLVM scalarises gathers on every AMD Zen,
    docs/performance.md#sample-loops)."""
    if "cpu family" not in ident:
        return ""
    parts = [ident.get("vendor_id", ""), f"family {ident['cpu family']}"]
    if "model" in ident:
        parts.append(f"model {ident['model']}")
    return " ".join(p for p in parts if p)


def _width(flags: set[str]) -> int:
    for flag, bits in _VECTOR_FLAGS:
        if flag in flags:
            return bits
    return 128


@functools.lru_cache(maxsize=1)
def _machine() -> dict[str, Any]:
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            info = _parse_cpuinfo(f.read())
    except OSError:
        info = {"model": "", "cores": 0, "flags": set(), "cpu_id": ""}
    return {
        "model": info["model"] or platform.processor() or platform.machine() or "unknown",
        "cores": info["cores"] or os.cpu_count() or 1,
        "flags": frozenset(info["flags"]),
        "cpu_id": info["cpu_id"],
    }


def cpu_info(cpuinfo: str | None = None) -> dict[str, Any]:
    """What jaxfx knows about this machine's CPU (read once from ``/proc/cpuinfo``).

    Args:
      cpuinfo: the text of a ``/proc/cpuinfo`` to describe instead of this machine's.
    Returns:
      A dict with ``model`` (str), ``cpu_id`` (x86 vendor, family and model number, e.g.
      ``"AuthenticAMD family 26 model 2"``, a Zen 5; ``""`` where ``/proc/cpuinfo`` has no
      ``cpu family``), ``cores`` (logical cores, int), ``flags`` (a sorted list of the
      vector-extension flags present, from ``sse4_2``, ``avx``, ``avx2``, ``fma``,
      ``avx512f``, ``avx512bw``, ``avx512vl``, ``avx512_vnni``, ``asimd``, ``sve``) and
      ``vector_width`` (bits, :func:`vector_width`). Benchmarks and reports print it.
    Raises:
      TypeError: ``cpuinfo`` given but not a string. (Where ``/proc/cpuinfo`` cannot be
      read, the model comes from :mod:`platform` and the flags are empty: width 128.)
    """
    if cpuinfo is None:
        m = _machine()
    else:
        if not isinstance(cpuinfo, str):
            raise TypeError(f"cpu_info: cpuinfo must be the text of /proc/cpuinfo, got {type(cpuinfo).__name__}")
        m = _parse_cpuinfo(cpuinfo)
    return {
        "model": m["model"],
        "cpu_id": m["cpu_id"],
        "cores": m["cores"],
        "flags": sorted(f for f in _SUMMARY_FLAGS if f in m["flags"]),
        "vector_width": _width(set(m["flags"])),
    }


def vector_width(flags: Any = None) -> int:
    """The widest SIMD register width (bits) the CPU flags allow: 512 with ``avx512f``, 256
    with ``avx2``/``avx``, else 128.

    Args:
      flags: an iterable of ``/proc/cpuinfo`` flag names; default this machine's.
    Returns:
      512, 256 or 128.
    Raises:
      TypeError: ``flags`` is a string (pass a list of names).
    """
    if flags is None:
        return _width(set(_machine()["flags"]))
    if isinstance(flags, (str, bytes)):
        raise TypeError(f"vector_width: flags must be an iterable of flag names, got {type(flags).__name__}")
    return _width(set(flags))


def compute_options(flags: Any = None) -> dict[str, Any]:
    """XLA:CPU options for compute-bound programs on a CPU with ``flags`` (default this one).

    Args:
      flags: as :func:`vector_width`.
    Returns:
      ``{"xla_cpu_prefer_vector_width": 512}`` where the CPU has AVX-512, else ``{}``
      (XLA's default, 256-bit preference, which is what AVX2 CPUs run fastest).
    Raises:
      TypeError: as :func:`vector_width`.
    """
    return {"xla_cpu_prefer_vector_width": 512} if vector_width(flags) >= 512 else {}


COMPUTE_OPTIONS: dict[str, Any] = compute_options()


def _staged(x: Any) -> bool:
    """Whether ``x`` is a tracer of a transformation that stages the call into an outer program:
    ``vmap``'s batch tracers alone do not (the batched call compiles on its own, options
    included), so they are looked through to the value they batch."""
    # by name: JAX does not export its batch tracer's class (jax.interpreters.batching no longer
    # has it); an unknown tracer counts as staged, the safe side (options then dropped)
    while type(x).__name__ == "BatchTracer" and isinstance(getattr(x, "val", None), (jax.Array, jax.core.Tracer)):
        x = x.val
    return isinstance(x, jax.core.Tracer)


def _tracing(args: Any, kwargs: Any) -> bool:
    """Whether this call happens while JAX traces an outer transformation: any tracer among
    the arguments (the outer ``jit``/``grad``/``vmap`` passes its tracers in), or, for a call
    with only closed-over values, a probe operation that comes out as a tracer (as it does
    under an outer ``jit``)."""
    leaves = jax.tree_util.tree_leaves((args, kwargs))
    if any(_staged(x) for x in leaves):
        return True
    probe = jax.lax.add(jax.numpy.int32(0), jax.numpy.int32(0))
    return isinstance(probe, jax.core.Tracer)


def compute_jit(fun: Callable[..., Any] | None = None, /, **jit_kwargs: Any) -> Any:
    """``jax.jit`` with :data:`COMPUTE_OPTIONS` (under any ``compiler_options`` you pass).

    ``compute_jit(f, static_argnames=...)`` returns the jitted ``f``; without ``f`` it is a
    decorator: ``@compute_jit(static_argnames=("samples",))``. Every other keyword goes to
    :func:`jax.jit` unchanged. Called while JAX traces another transformation (an argument is
    a tracer, or the trace state is not the eager one), where JAX refuses nested compiler
    options, it is the plain ``jax.jit`` of ``f``.
    Example: ``v = compute_jit(lambda g: ssao(g, cam, estimator="gtao"))(gbuffer)``.

    Args:
      fun: the function to compile (or omitted, for the decorator form).
      **jit_kwargs: :func:`jax.jit`'s keywords; ``compiler_options`` are merged over
        :data:`COMPUTE_OPTIONS`.
    Returns:
      The compiled function (or a decorator).
    Raises:
      TypeError: ``fun`` is not callable.
    """
    options = {**COMPUTE_OPTIONS, **(jit_kwargs.pop("compiler_options", None) or {})}
    if fun is None:
        return functools.partial(compute_jit, compiler_options=options, **jit_kwargs)
    if not callable(fun):
        raise TypeError(f"compute_jit: fun must be callable, got {type(fun).__name__}")
    top = jax.jit(fun, compiler_options=options, **jit_kwargs) if options else jax.jit(fun, **jit_kwargs)
    nested = jax.jit(fun, **jit_kwargs)

    @functools.wraps(fun)
    def call(*args: Any, **kwargs: Any) -> Any:
        return (nested if _tracing(args, kwargs) else top)(*args, **kwargs)

    return call
