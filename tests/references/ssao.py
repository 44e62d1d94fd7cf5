"""numpy references of two SSAO estimators, written from their documented formulas.

Independent of the implementation's tables: the 4x4 Bayer noise, the hemisphere kernel and
XeGTAO's step jitter are generated here from the constructions documented in docs/ssao.md
(#conventions, noise) and in the estimators' docstrings, and the estimators are evaluated
per pixel in float64 (plain loops over samples, vectorised over pixels). Conventions as
docs/design.md#conventions: focal length ``f = H / (2 tan(fov_y/2))``; pixel ``(i, j)`` has
its centre at ``(j + 0.5, i + 0.5)`` and sees the view point ``(x_c z, y_c z, -z)`` with
``x_c = (j + 0.5 - W/2)/f``, ``y_c = (H/2 - i - 0.5)/f``; nearest fetches clamped to the image;
sky (non-finite or non-positive depth) is output 1 and is fetched 1000x beyond the farthest
surface.

Used by tests/effects/test_ssao.py and as the numpy peer row of scripts/bench_ssao.py.
"""

from __future__ import annotations

import math

import numpy as np

BAYER4 = np.array([[0, 8, 2, 10], [12, 4, 14, 6], [3, 11, 1, 9], [15, 7, 13, 5]])  # the classic 4x4 ordered dither
GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def tile4_noise(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` (H, W): ``a = (B[i % 4, j % 4] + 0.5) / 16`` and ``b = frac(4 a)``."""
    a = (BAYER4[np.arange(height)[:, None] % 4, np.arange(width)[None, :] % 4] + 0.5) / 16.0
    return a, np.mod(4.0 * a, 1.0)


def van_der_corput(k: int) -> float:
    """Base-2 radical inverse of ``k`` (bits mirrored about the binary point)."""
    out, scale = 0.0, 0.5
    while k:
        out += (k & 1) * scale
        k >>= 1
        scale *= 0.5
    return out


def hemisphere_kernel(n: int) -> np.ndarray:
    """(n, 3) tangent-space kernel: direction ``k`` on a Fibonacci spiral, cosine-distributed
    (``u = (k + 0.5)/n``, azimuth ``k`` golden angles ``pi (3 - sqrt 5)``, ``(sqrt(u) cos,
    sqrt(u) sin, sqrt(1 - u))``), length ``0.1 + 0.9 v^2`` with ``v`` the radical inverse of ``k + 1``."""
    out = np.zeros((n, 3))
    for k in range(n):
        u = (k + 0.5) / n
        phi = k * math.pi * (3.0 - math.sqrt(5.0))
        v = van_der_corput(k + 1)
        out[k] = np.array([math.sqrt(u) * math.cos(phi), math.sqrt(u) * math.sin(phi), math.sqrt(1.0 - u)]) * (
            0.1 + 0.9 * v * v
        )
    return out


def _frame(depth, normal, tan_half_fov, radius, dtype=np.float64):
    """Radius-unit positions, normals, sky and the fetch table of a frame (in ``dtype``)."""
    depth = np.asarray(depth, dtype)
    normal = np.asarray(normal, dtype)
    h, w = depth.shape
    f = h / (2.0 * tan_half_fov)
    sky = ~(np.isfinite(depth) & (depth > 0))
    z = np.where(sky, 1.0, depth) / radius
    zfetch = np.where(sky, 1e3 * (z[~sky].max(initial=0.0) + 1.0), z)
    xc = ((np.arange(w) + 0.5 - 0.5 * w) / f)[None, :]
    yc = ((0.5 * h - 0.5 - np.arange(h)) / f)[:, None]
    xc, yc = xc.astype(dtype), yc.astype(dtype)
    n = np.where(sky[..., None], np.asarray((0.0, 0.0, 1.0), dtype), normal)
    return dict(h=h, w=w, f=f, sky=sky, z=z, zfetch=zfetch, p=np.stack([xc * z, yc * z, -z], -1), n=n)


def _point_at(fr, row, col):
    """The scene point at integer pixel (row, col) (clamped), in radius units, and its depth."""
    row = np.clip(row, 0, fr["h"] - 1)
    col = np.clip(col, 0, fr["w"] - 1)
    zs = fr["zfetch"][row, col]
    x = (col + 0.5 - 0.5 * fr["w"]) / fr["f"] * zs
    y = (0.5 * fr["h"] - 0.5 - row) / fr["f"] * zs
    return np.stack([x, y, -zs], -1), zs


def _duff_basis(n):
    """Tangent and bitangent of Duff et al. 2017 ("Building an Orthonormal Basis, Revisited")."""
    nx, ny, nz = n[..., 0], n[..., 1], n[..., 2]
    sign = np.where(nz >= 0, 1.0, -1.0)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t = np.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], -1)
    bt = np.stack([b, sign + ny * ny * a, -ny], -1)
    return t, bt


def hemisphere(
    depth, normal, tan_half_fov, *, radius=0.5, bias=0.05, start=1.0, end=3.0, power=1.0, samples=16, dtype=np.float64
):
    """Normal-oriented hemisphere SSAO with the normal comparison and a smoothstep range check
    (:func:`jaxfx.effects.ssao.hemisphere`'s docstring, ``noise="tile4"``), float64.

    Kernel point ``k`` of :func:`hemisphere_kernel`, in the tangent frame of Duff et al.'s basis
    turned about the normal by ``2 pi a``, scaled by the radius, is projected; with ``z_s`` the
    fetched depth there and ``q`` the fetched point, it is occluded when ``z_s < z_sample - bias``
    and ``(q - p).n > bias`` (radius units), weighted by the smoothstep of
    ``clip((end - |z_p - z_s|)/(end - start), 0, 1)``. ``V = (1 - mean)^power``. Computed in
    ``dtype`` (float64 for the tests; the benchmark's numpy row uses float32).
    """
    fr = _frame(depth, normal, tan_half_fov, radius, dtype)
    a, _ = tile4_noise(fr["h"], fr["w"])
    c, s = (np.asarray(g(2.0 * math.pi * a)[..., None], dtype) for g in (np.cos, np.sin))
    t0, b0 = _duff_basis(fr["n"])
    t, bt = c * t0 + s * b0, c * b0 - s * t0
    p, n, z = fr["p"], fr["n"], fr["z"]
    acc = np.zeros_like(z)
    for kx, ky, kz in hemisphere_kernel(samples).astype(dtype):
        q = p + kx * t + ky * bt + kz * n
        ds = -q[..., 2]
        dsafe = np.maximum(ds, 1e-6)
        col = np.floor(np.clip(fr["f"] * q[..., 0] / dsafe + 0.5 * fr["w"], 0, fr["w"] - 1)).astype(int)
        row = np.floor(np.clip(0.5 * fr["h"] - fr["f"] * q[..., 1] / dsafe, 0, fr["h"] - 1)).astype(int)
        point, zs = _point_at(fr, row, col)
        above = np.sum((point - p) * n, -1)
        occluded = (zs < ds - bias) & (above > bias)
        r = np.clip((end - np.abs(z - zs)) / (end - start), 0.0, 1.0)
        acc += occluded * r * r * (3.0 - 2.0 * r)
    v = np.maximum(1.0 - acc / samples, 0.0) ** power
    return np.where(fr["sky"], 1.0, np.clip(v, 0.0, 1.0)).astype(dtype)


def gtao(
    depth,
    normal,
    tan_half_fov,
    *,
    radius=0.5,
    radius_multiplier=1.457,
    start=1.0 - 0.615,
    end=1.0,
    distribution_power=2.0,
    final_power=2.2,
    slices=3,
    steps=3,
):
    """GTAO (:func:`jaxfx.effects.ssao.gtao`'s docstring, ``noise="tile4"``, no thin-occluder
    compensation, a :class:`~jaxfx.effects.ssao.LinearFalloff`), float64, with ``np.arctan2``.

    Slice ``k`` at screen angle ``pi (k + a)/slices``; step ``j`` per side at
    ``((j + frac(b + (k + j steps) golden))/steps)^power r_px + 1.3`` pixels (``r_px = f R/z``),
    snapped to the nearest pixel; each side's horizon sine is ``max(0, max_j w(|d|) sin e)`` with
    ``sin e = d.n/|d|`` (``d = q - p``, radius units; 0 for ``|d|`` under 1e-3 pixel); the slice
    integral ``|n_p| (a(h0) + a(h1))`` over the same for horizons at the tangent.
    """
    big_r = radius * radius_multiplier
    fr = _frame(depth, normal, tan_half_fov, big_r)
    a, b = tile4_noise(fr["h"], fr["w"])
    p, n, z, f = fr["p"], fr["n"], fr["z"], fr["f"]
    view = -p / np.linalg.norm(p, axis=-1, keepdims=True)
    n_dot_v_signed = np.sum(n * view, -1)
    n_dot_v = np.maximum(n_dot_v_signed, 0.0)
    rows = np.arange(fr["h"])[:, None] + np.zeros_like(z, int)
    cols = np.arange(fr["w"])[None, :] + np.zeros_like(z, int)
    r_px = f / z
    near = 1e-3 / f * z
    occluded = np.zeros_like(z)
    unoccluded = np.zeros_like(z)
    for k in range(slices):
        phi = math.pi * (k + a) / slices
        c, s = np.cos(phi), np.sin(phi)
        dv = c * view[..., 0] + s * view[..., 1]
        n_dot_o = (n[..., 0] * c + n[..., 1] * s - dv * n_dot_v_signed) / np.sqrt(1.0 - dv * dv)
        horizon = [np.zeros_like(z), np.zeros_like(z)]
        for j in range(steps):
            jitter = np.mod(b + (k + j * steps) * GOLDEN, 1.0)
            t = ((j + jitter) / steps) ** distribution_power * r_px + 1.3
            for side, sign in enumerate((-1.0, 1.0)):
                col = np.floor(cols + 0.5 + sign * t * c).astype(int)
                row = np.floor(rows + 0.5 - sign * t * s).astype(int)  # screen y is down
                point, _ = _point_at(fr, row, col)
                d = point - p
                dist = np.linalg.norm(d, axis=-1)
                far = dist > near
                sin_e = np.where(far, np.sum(d * n, -1) / np.where(far, dist, 1.0), 0.0)
                w = np.clip((end - dist) / (end - start), 0.0, 1.0)
                horizon[side] = np.maximum(horizon[side], w * sin_e)
        proj = np.sqrt(n_dot_o**2 + n_dot_v**2)  # |n_p|, the normal projected into the slice
        gamma = np.arctan2(n_dot_o, n_dot_v)  # its angle from the view vector
        delta0, delta1 = (np.arcsin(np.clip(hh / proj, 0.0, 1.0)) for hh in horizon)
        h0, h1 = gamma - 0.5 * math.pi + delta0, gamma + 0.5 * math.pi - delta1

        def inner(hh, gamma=gamma):  # a(h) = (cos g + 2 h sin g - cos(2 h - g)) / 4
            return 0.25 * (np.cos(gamma) + 2.0 * hh * np.sin(gamma) - np.cos(2.0 * hh - gamma))

        occluded += proj * (inner(h0) + inner(h1))
        unoccluded += proj * (np.cos(gamma) + gamma * np.sin(gamma))
    vis = np.where(unoccluded > 0, occluded / np.where(unoccluded > 0, unoccluded, 1.0), 1.0)
    return np.where(fr["sky"], 1.0, np.clip(vis, 0.0, 1.0) ** final_power)
