"""Fusion control shared by the multi-pass effects (private; docs/performance.md#separable-filters-and-fusion).

:func:`own_buffer` is the one place jaxfx forces an intermediate into a buffer of its own,
so a JAX/XLA upgrade that changes the trick is fixed here (tests/effects/test_blur.py checks
the compiled HLO).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import lax


def own_buffer(fn: Callable[..., Any], x: jax.Array, *args: Any, in_place: bool = False) -> Any:
    """``fn(x, *args)`` with ``x`` forced into a buffer of its own first.

    See docs/performance.md#separable-filters-and-fusion.

    XLA:CPU fuses a cheap producer (the first pass) into every consumer that reads it, so
    a second pass of K taps recomputes the first pass K times (K^2 work), and
    ``lax.optimization_barrier`` does not stop that on CPU. Fusion never crosses into a
    control-flow body, so ``fn`` runs as the taken branch of a ``lax.cond`` whose
    predicate XLA cannot prove (a constant ``True`` behind an optimization barrier): ``x``
    is written once and every tap reads it. This is the one-trip ``while_loop`` trick of
    docs/performance.md#separable-filters-and-fusion in the form that costs nothing else: a
    ``while_loop`` must copy its result back into the loop state (one more pass over the image)
    and is not reverse-differentiable, while ``cond`` writes the branch result in place and
    differentiates (the pass's transpose also runs inside a ``cond``). With
    ``in_place`` (``fn`` returns an updated ``x``), the untaken branch returns ``x`` so XLA
    can update ``x``'s buffer instead of copying it. The predicate is unbatched, so
    ``vmap`` keeps the ``cond``. Every multi-pass filter in jaxfx.effects (blur, bilateral,
    sdf) goes through this one helper; tests/effects/test_blur.py checks the compiled
    HLO so a JAX/XLA upgrade cannot silently undo it.
    """
    taken = lax.optimization_barrier(jnp.ones((), bool))
    if in_place:  # fn updates x: the untaken branch passes x on, so the result may alias x
        return lax.cond(taken, fn, lambda y, *_: y, x, *args)
    out = jax.eval_shape(fn, x, *args)
    untaken = lambda *_: jax.tree.map(lambda o: jnp.zeros(o.shape, o.dtype), out)  # noqa: E731
    return lax.cond(taken, fn, untaken, x, *args)
