"""jaxfx.xla: compute_jit forwards jaxfx's options (and the caller's) to XLA."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxfx import xla


def _f(x, n):
    return jnp.sqrt(x * x + n)


def test_compute_jit_matches_jit_as_call_and_decorator():
    x = jnp.linspace(0.0, 3.0, 1000, dtype=jnp.float32)
    expected = np.sqrt(np.asarray(x, np.float64) ** 2 + 2.0)
    called = xla.compute_jit(_f, static_argnames="n")(x, n=2)
    decorated = xla.compute_jit(static_argnames="n")(_f)(x, n=2)
    for out in (called, decorated):
        assert out.dtype == jnp.float32
        np.testing.assert_allclose(np.asarray(out), expected, rtol=1e-6)
    # inside another jit, under grad and under vmap it is an ordinary traced function
    g = xla.compute_jit(_f, static_argnames="n")
    inner = jax.jit(jax.vmap(lambda v: g(v, n=2)))(x[None])
    np.testing.assert_allclose(np.asarray(inner[0]), expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.vmap(lambda v: g(v, n=2))(x[None])[0]), expected, rtol=1e-6)
    grad = jax.grad(lambda v: jnp.sum(g(v, n=2)))(x)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(x) / expected, rtol=1e-5)


def test_compute_jit_forwards_options_and_lets_the_caller_override():
    x = jnp.ones(8)
    assert xla.COMPUTE_OPTIONS == xla.compute_options()
    out = xla.compute_jit(lambda v: v + 1, compiler_options={"xla_cpu_prefer_vector_width": 256})(x)
    np.testing.assert_array_equal(np.asarray(out), 2.0)
    # an option XLA does not know reaches XLA (and is refused there): options are forwarded
    with pytest.raises(Exception, match="no_such_option"):
        xla.compute_jit(lambda v: v + 1, compiler_options={"xla_no_such_option": 1})(x)


def test_compute_jit_rejects_a_non_callable():
    with pytest.raises(TypeError, match="compute_jit: fun must be callable, got int"):
        xla.compute_jit(3)


# /proc/cpuinfo excerpts (the flag lines abridged) of the two CPU kinds the project measured on
_AVX512 = "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) 8375C\nflags\t\t: fpu sse2 avx avx2 fma avx512f\n"
_ZEN3 = (
    "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\n"
    "model name\t: AMD EPYC 7R13\nflags\t\t: fpu sse2 avx avx2 fma\nprocessor\t: 1\n"
    "vendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\n"
)


def test_vector_width_and_options_follow_the_cpu_flags():
    avx512 = xla.cpu_info(_AVX512)
    zen3 = xla.cpu_info(_ZEN3)
    assert avx512["model"].startswith("Intel") and zen3["cores"] == 2
    # the vendor, family and model number name the core generation ("AMD EPYC" does not);
    # "model" the number is not "model name"
    assert zen3["model"] == "AMD EPYC 7R13" and zen3["cpu_id"] == "AuthenticAMD family 25 model 1"
    assert avx512["cpu_id"] == ""
    assert avx512["vector_width"] == 512 and zen3["vector_width"] == 256 and zen3["flags"] == ["avx", "avx2", "fma"]
    assert xla.vector_width(avx512["flags"]) == 512 and xla.vector_width(zen3["flags"]) == 256
    assert xla.vector_width([]) == 128
    # 512-bit preferred vectors only with AVX-512 (issue: on Zen 3 they made SSAO slower)
    assert xla.compute_options(avx512["flags"]) == {"xla_cpu_prefer_vector_width": 512}
    assert xla.compute_options(zen3["flags"]) == {}
    info = xla.cpu_info()
    assert set(info) == {"model", "cpu_id", "cores", "flags", "vector_width"}
    assert info["cores"] >= 1 and info["vector_width"] in (128, 256, 512)
    assert xla.COMPUTE_OPTIONS == xla.compute_options()
    with pytest.raises(TypeError, match="vector_width: flags must be an iterable"):
        xla.vector_width("avx2")


def test_compute_jit_nested_with_closed_over_values_only():
    # no tracer among the arguments, but an outer jit is tracing: the nested form is used
    c = jnp.arange(4.0)
    g = xla.compute_jit(lambda: c * 2, compiler_options={"xla_cpu_prefer_vector_width": 256})
    out = jax.jit(lambda v: g() + v)(jnp.ones(4))
    np.testing.assert_array_equal(np.asarray(out), np.arange(4.0) * 2 + 1)


def test_compute_jit_keeps_its_options_under_vmap_alone():
    # under vmap alone the batched call compiles on its own, so the options apply (a bogus one
    # fails); vmap's tracers had been taken for an outer jit's and the options dropped
    f = xla.compute_jit(lambda x: x * 2, compiler_options={"xla_cpu_prefer_vector_width": "bogus"})
    with pytest.raises(Exception, match="(?i)prefer_vector_width|invalid"):
        jax.block_until_ready(jax.vmap(f)(jnp.ones((2, 3))))
    g = xla.compute_jit(lambda x: x * 2)
    np.testing.assert_array_equal(jax.jit(lambda x: jax.vmap(g)(x))(jnp.ones((2, 3))), 2 * np.ones((2, 3)))
