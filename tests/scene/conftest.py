"""An independent float64 numpy ray caster for the scene tests.

Written from docs/design.md#scene-format and the uv rules in jaxfx.scene.primitives' docstring only: pixel rays
from the formula, spheres by the textbook quadratic, triangles by solving the 3x3 system
``o + t d = v0 + b1 e1 + b2 e2`` with numpy.linalg, boxes by brute-force slabs, and
near/far clipping on linear depth. It shares no code with jaxfx.scene.raytrace.
"""

import numpy as np
import pytest


def np_camera(cam):
    eye, target = np.asarray(cam["eye"], float), np.asarray(cam["target"], float)
    up = np.asarray(cam.get("up", (0, 0, 1)), float)
    f = (target - eye) / np.linalg.norm(target - eye)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    w, h = cam["width"], cam["height"]
    t = np.tan(np.radians(cam["fov_y_deg"]) / 2)
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    x = 2 * (j + 0.5) / w - 1
    y = 1 - 2 * (i + 0.5) / h
    d = f + (x * t * w / h)[..., None] * r + (y * t)[..., None] * u
    return eye, d / np.linalg.norm(d, axis=-1, keepdims=True), (r, u, f)


def _plane_uv(n, rel):
    e = np.array([0.0, 0.0, 1.0]) if abs(n[1]) > 0.9 else np.array([0.0, 1.0, 0.0])
    t1 = np.cross(e, n)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    return np.array([rel @ t1, rel @ t2])


def _candidates(q, o, d):
    """All (t, normal, uv) where the ray meets primitive q (any t)."""
    kind = q["type"]
    out = []
    if kind == "sphere":
        c, r = np.asarray(q["center"], float), q["radius"]
        f = o - c
        b = f @ d
        disc = b * b - (f @ f - r * r)
        if disc >= 0:
            for t in (-b - np.sqrt(disc), -b + np.sqrt(disc)):
                n = (o + t * d - c) / r
                uv = (0.5 + np.arctan2(n[1], n[0]) / (2 * np.pi), np.arctan2(np.hypot(n[0], n[1]), n[2]) / np.pi)
                out.append((t, n, np.array(uv)))
    elif kind == "plane":
        p, n = np.asarray(q["point"], float), np.asarray(q["normal"], float)
        n = n / np.linalg.norm(n)
        if abs(n @ d) > 1e-300:
            t = (p - o) @ n / (n @ d)
            out.append((t, n, _plane_uv(n, o + t * d - p)))
    elif kind == "box":
        lo, hi = np.asarray(q["min"], float), np.asarray(q["max"], float)
        for k in range(3):
            if d[k] == 0:
                continue
            for bound in (lo[k], hi[k]):
                t = (bound - o[k]) / d[k]
                p = o + t * d
                a, b = (k + 1) % 3, (k + 2) % 3
                if lo[a] <= p[a] <= hi[a] and lo[b] <= p[b] <= hi[b]:
                    n = np.eye(3)[k]
                    uv = np.array([(p[a] - lo[a]) / (hi[a] - lo[a]), (p[b] - lo[b]) / (hi[b] - lo[b])])
                    out.append((t, n, uv))
    else:
        v = np.asarray(q["vertices"], float)
        uvs = np.asarray(q["uv"], float) if "uv" in q else None
        for face in q["faces"]:
            v0, v1, v2 = v[face]
            m = np.stack([-d, v1 - v0, v2 - v0], axis=1)
            if abs(np.linalg.det(m)) < 1e-14:
                continue
            t, b1, b2 = np.linalg.solve(m, o - v0)
            if b1 >= 0 and b2 >= 0 and b1 + b2 <= 1:
                n = np.cross(v1 - v0, v2 - v0)
                n /= np.linalg.norm(n)
                if uvs is None:
                    uv = np.array([b1, b2])
                else:
                    w = uvs[face]
                    uv = (1 - b1 - b2) * w[0] + b1 * w[1] + b2 * w[2]
                out.append((t, n, uv))
    return out


def np_trace(d):
    """Reference G-buffer (dict of float64 arrays) of a scene document ``d``."""
    cam = d["camera"]
    eye, rays, (r, u, f) = np_camera(cam)
    near, far = cam.get("near", 0.1), cam.get("far", 100.0)
    h, w = rays.shape[:2]
    depth = np.full((h, w), np.inf)
    normal = np.zeros((h, w, 3))
    normal[..., 2] = 1.0
    world = np.zeros((h, w, 3))
    pos = np.zeros((h, w, 3))
    uv = np.zeros((h, w, 2))
    pid = np.full((h, w), -1)
    for i in range(h):
        for j in range(w):
            dd = rays[i, j]
            best = None
            for k, q in enumerate(d["primitives"]):
                for t, n, tuv in _candidates(q, eye, dd):
                    z = t * (dd @ f)
                    if near < z < far and (best is None or t < best[0]):
                        best = (t, n, tuv, k)
            if best is None:
                continue
            t, n, tuv, k = best
            n = -n if n @ dd > 0 else n
            depth[i, j] = t * (dd @ f)
            world[i, j] = n
            normal[i, j] = [n @ r, n @ u, -(n @ f)]
            pos[i, j] = eye + t * dd
            uv[i, j] = tuv
            pid[i, j] = k
    return {"depth": depth, "normal": normal, "world_normal": world, "position": pos, "uv": uv, "prim_id": pid}


@pytest.fixture
def reference_trace():
    """The numpy reference ray caster ``np_trace(scene_dict) -> dict of arrays``."""
    return np_trace


@pytest.fixture
def reference_rays():
    """``np_camera(camera_dict) -> (eye, rays (H, W, 3), (r, u, f))`` from docs/design.md#scene-format."""
    return np_camera
