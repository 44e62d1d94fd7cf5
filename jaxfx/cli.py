"""The ``jaxfx`` command.

    jaxfx --version
    jaxfx demo [SCENE] [--out DIR] [--estimator NAME] [--gt-samples N]
    jaxfx render SCENE --out DIR [--samples N] [--max-distance D] [--seed S]

Each subcommand is one ``_add_<name>(subparsers)`` function that declares its arguments and
one ``_cmd_<name>(args) -> int`` function that runs it; :func:`main` dispatches.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jaxfx

__all__ = ["main", "build_parser"]


def _add_render(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "render",
        help="ray-trace a scene's G-buffer and ground-truth AO",
        description=(
            "Ray-trace SCENE (a JSON scene file or a built-in name) and write DIR/gbuffer.npz "
            "with arrays depth (linear view depth, +inf = sky), normal (view space, facing the "
            "camera), world_normal, position (world), uv, prim_id (-1 = sky), mask, ao "
            "(visibility, 1 = unoccluded) and ao_stderr, plus ao.png, depth.png (near = white, "
            "sky = black) and normal.png ((n + 1) / 2, sky = black). Prints rays per second. "
            'Defaults for --samples, --max-distance and --seed come from the scene\'s "ao" block.'
        ),
    )
    p.add_argument("scene", metavar="SCENE", help="scene JSON path or built-in name")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--samples", type=int, default=None, metavar="N", help="AO rays per pixel")
    p.add_argument("--max-distance", type=float, default=None, metavar="D", help="AO ray length (world units)")
    p.add_argument("--seed", type=int, default=None, metavar="S", help="PRNG seed")
    p.add_argument("--width", type=int, default=None, help="override the camera's width (pixels)")
    p.add_argument("--height", type=int, default=None, help="override the camera's height (pixels)")
    p.add_argument("--sampler", choices=("r2", "random"), default="r2", help="AO sample sequence (default r2)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=_cmd_render)


def _resized(scene, width: int | None, height: int | None):
    """The scene with its camera at another resolution (same fov_y, eye and basis)."""
    from jaxfx.camera import camera_from_dict
    from jaxfx.scene import scene_from_dict, scene_to_dict

    if width is None and height is None:
        return scene
    d = scene_to_dict(scene)
    d["camera"]["width"] = width or d["camera"]["width"]
    d["camera"]["height"] = height or d["camera"]["height"]
    return scene_from_dict({**d, "camera": camera_from_dict(d["camera"], dtype=scene.dtype)})


def _checked_scene(cmd: str, args: argparse.Namespace, *, counts: Sequence[str], lengths: Sequence[str]):
    """Check the integer options ``counts`` (>= 1) and the length options ``lengths`` (> 0),
    then load ``args.scene`` at ``--width``/``--height``. On bad input print one line naming
    ``jaxfx CMD`` and the option to stderr and return None."""
    from jaxfx.scene import SceneError, load_scene

    for name in counts:
        value = getattr(args, name)
        if value is not None and value < 1:
            print(f"jaxfx {cmd}: --{name.replace('_', '-')} must be >= 1, got {value}", file=sys.stderr)
            return None
    for name in lengths:
        value = getattr(args, name)
        if value is not None and not value > 0:
            print(f"jaxfx {cmd}: --{name.replace('_', '-')} must be > 0, got {value}", file=sys.stderr)
            return None
    try:
        return _resized(load_scene(args.scene), args.width, args.height)
    except (SceneError, ValueError, OSError) as e:
        print(f"jaxfx {cmd}: {e}", file=sys.stderr)
        return None


def _cmd_render(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from jaxfx.io import write_npz, write_png
    from jaxfx.scene import ambient_occlusion, gbuffer
    from jaxfx.xla import COMPUTE_OPTIONS

    scene = _checked_scene("render", args, counts=("samples", "width", "height"), lengths=("max_distance",))
    if scene is None:
        return 2
    samples = args.samples or scene.ao.samples
    max_distance = args.max_distance if args.max_distance is not None else scene.ao.max_distance
    seed = args.seed if args.seed is not None else scene.ao.seed
    h, w = scene.shape

    progress = not args.quiet
    key = jax.random.key(seed)
    trace = jax.jit(lambda sc: gbuffer(sc, progress=progress), compiler_options=COMPUTE_OPTIONS)
    occlusion = jax.jit(
        lambda k, sc, g: ambient_occlusion(
            k, sc, g, samples=samples, max_distance=max_distance, sampler=args.sampler, progress=progress
        ),
        compiler_options=COMPUTE_OPTIONS,
    )
    t0 = time.perf_counter()
    trace = trace.lower(scene).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    gb = jax.block_until_ready(trace(scene))
    t_primary = time.perf_counter() - t0
    t0 = time.perf_counter()
    occlusion = occlusion.lower(key, scene, gb).compile()
    t_compile += time.perf_counter() - t0
    t0 = time.perf_counter()
    ao, err = jax.block_until_ready(occlusion(key, scene, gb))
    t_ao = time.perf_counter() - t0

    out = Path(args.out)
    host = {
        k: np.asarray(getattr(gb, k)) for k in ("depth", "normal", "world_normal", "position", "uv", "prim_id", "mask")
    }
    host["ao"], host["ao_stderr"] = np.asarray(ao), np.asarray(err)
    write_npz(out / "gbuffer.npz", **host)
    mask = host["mask"]
    write_png(out / "ao.png", host["ao"])
    depth = host["depth"]
    if mask.any():
        lo, hi = float(depth[mask].min()), float(depth[mask].max())
        shade = 1.0 - (depth - lo) / (hi - lo) if hi > lo else np.ones_like(depth)
    else:
        shade = np.zeros_like(depth)
    write_png(out / "depth.png", np.where(mask, shade, 0.0))
    write_png(out / "normal.png", np.where(mask[..., None], 0.5 * (host["normal"] + 1.0), 0.0))

    n_ao = int(mask.sum()) * samples
    print(
        f"jaxfx render: {args.scene} {w}x{h}, {samples} AO samples, max_distance={max_distance}, seed={seed}\n"
        f"primary rays: {h * w} in {t_primary:.3f} s ({h * w / t_primary / 1e6:.2f} Mray/s)\n"
        f"AO rays: {n_ao} in {t_ao:.3f} s ({n_ao / t_ao / 1e6:.2f} Mray/s; sky pixels not counted)\n"
        f"compilation: {t_compile:.2f} s\n"
        f"wrote {out / 'gbuffer.npz'}, ao.png, depth.png, normal.png"
    )
    return 0


def _add_demo(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo",
        help="the main job: G-buffer -> SSAO -> bilateral blur -> composite, against ray-traced AO",
        description=(
            "Ray-trace SCENE's G-buffer (a built-in name or a JSON path; default cornell_box), run "
            "a screen-space AO estimator and the depth/normal-aware bilateral denoiser (X then Y), "
            "shade the frame with the result, and ray-trace ground-truth AO to measure the error. "
            "Prints each pass's compile time and median run time beside the error against ground "
            "truth, and writes DIR/color.png, ao_raw.png, ao.png, ao_gt.png and panel.png "
            "(colour | raw SSAO | denoised | ground truth)."
        ),
    )
    p.add_argument(
        "scene",
        metavar="SCENE",
        nargs="?",
        default="cornell_box",
        help="built-in name or JSON path (default cornell_box)",
    )
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    p.add_argument(
        "--estimator", default="gtao", help="SSAO estimator: crytek, hemisphere, sao, hbao or gtao (default gtao)"
    )
    p.add_argument(
        "--gt-samples", type=int, default=64, metavar="N", help="ground-truth AO rays per pixel (default 64)"
    )
    p.add_argument(
        "--radius",
        type=float,
        default=None,
        metavar="R",
        help="SSAO radius in world units (default: the scene's ao.max_distance, else 0.15 x the median depth); "
        "the ground truth counts hits within the estimator's effective radius",
    )
    p.add_argument("--width", type=int, default=None, help="override the camera's width (pixels)")
    p.add_argument("--height", type=int, default=None, help="override the camera's height (pixels)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the ground truth")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per pass after compilation")
    p.set_defaults(func=_cmd_demo)


def _timed(fn, *args, repeats: int, compute: bool = False):
    """``(result, compile_s, median_run_s)`` of a jitted ``fn`` (with :mod:`jaxfx.xla`'s
    options for compute-bound passes when ``compute``)."""
    import statistics

    import jax

    from jaxfx.xla import COMPUTE_OPTIONS

    t0 = time.perf_counter()
    compiled = jax.jit(fn, compiler_options=COMPUTE_OPTIONS if compute else None).lower(*args).compile()
    t_compile = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - t0)
    return out, t_compile, statistics.median(runs)


def _cmd_demo(args: argparse.Namespace) -> int:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxfx import metrics
    from jaxfx.effects import bilateral, ssao
    from jaxfx.io import write_png
    from jaxfx.scene import ambient_occlusion, gbuffer

    if args.estimator not in ssao.ESTIMATORS:
        print(f"jaxfx demo: --estimator must be one of {ssao.ESTIMATORS}, got {args.estimator!r}", file=sys.stderr)
        return 2
    scene = _checked_scene("demo", args, counts=("gt_samples", "width", "height", "repeats"), lengths=("radius",))
    if scene is None:
        return 2
    cam = scene.camera
    h, w = scene.shape

    rows = []
    gb, c, r = _timed(gbuffer, scene, repeats=1, compute=True)
    rows.append(("G-buffer (ray traced)", c, r))
    depth = np.asarray(gb.depth)
    finite = depth[np.isfinite(depth)]
    radius = args.radius or scene.ao.max_distance or (0.15 * float(np.median(finite)) if finite.size else 1.0)
    params = dataclasses.replace(ssao.default_params(args.estimator), radius=jnp.asarray(radius, jnp.float32))
    reach = radius * float(getattr(params, "radius_multiplier", 1.0))
    print(
        f"jaxfx demo: {args.scene} {w}x{h}, {args.estimator} radius {radius:.4g} (reach {reach:.4g}), "
        f"ground truth {args.gt_samples} rays/pixel bounded at {reach:.4g}"
    )
    ao_raw, c, r = _timed(lambda g, p: ssao.ssao(g, cam, p), gb, params, repeats=args.repeats, compute=True)
    rows.append((f"SSAO {args.estimator}", c, r))
    ao, c, r = _timed(
        lambda a, g: bilateral.cross_bilateral(a, g.depth, g.normal), ao_raw, gb, repeats=args.repeats, compute=True
    )
    rows.append(("bilateral blur X, Y", c, r))

    def shade(a, g):
        # albedo x (ambient + headlight Lambert), both occluded by AO; sky light blue
        lambert = jnp.clip(g.normal[..., 2], 0.0, 1.0)
        lit = g.albedo * (a * (0.35 + 0.65 * lambert))[..., None]
        return jnp.where(g.mask[..., None], lit, jnp.asarray([[[0.55, 0.7, 0.9]]], lit.dtype))

    color, c, r = _timed(shade, ao, gb, repeats=args.repeats)
    rows.append(("composite", c, r))
    key = jax.random.key(args.seed)
    (gt, se), c, r = _timed(
        lambda k, g: ambient_occlusion(k, scene, g, samples=args.gt_samples, max_distance=reach),
        key,
        gb,
        repeats=1,
        compute=True,
    )
    rows.append((f"ground truth AO ({args.gt_samples} spp)", c, r))

    mask = gb.mask
    print(f"{'pass':<28} {'compile s':>9} {'run ms':>9}")
    for name, c, r in rows:
        print(f"{name:<28} {c:>9.2f} {r * 1e3:>9.2f}")
    frame = sum(r for name, _, r in rows[1:4])
    print(f"{'frame (SSAO+blur+composite)':<28} {'':>9} {frame * 1e3:>9.2f}")
    e_raw = float(metrics.rmse(ao_raw, gt, mask=mask))
    e_blur = float(metrics.rmse(ao, gt, mask=mask))
    noise = float(metrics.rmse(se, jnp.zeros_like(se), mask=mask))
    print(
        f"AO RMSE vs ground truth: raw {e_raw:.4f}, denoised {e_blur:.4f} "
        f"(ground-truth standard error, RMS {noise:.4f})"
    )

    out = Path(args.out)
    write_png(out / "color.png", color)
    write_png(out / "ao_raw.png", ao_raw)
    write_png(out / "ao.png", ao)
    write_png(out / "ao_gt.png", gt)
    grey = lambda a: np.repeat(np.asarray(a)[..., None], 3, axis=-1)  # noqa: E731
    panel = np.concatenate([np.asarray(color), grey(ao_raw), grey(ao), grey(gt)], axis=1)
    write_png(out / "panel.png", panel)
    print(f"wrote {out / 'color.png'}, ao_raw.png, ao.png, ao_gt.png, panel.png")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxfx`` argument parser with every subcommand registered."""
    parser = argparse.ArgumentParser(prog="jaxfx", description="Screen-space rendering effects in JAX.")
    parser.add_argument("--version", action="version", version=f"jaxfx {jaxfx.__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_demo(subparsers)
    _add_render(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``jaxfx`` command with ``argv`` (default ``sys.argv[1:]``); returns the exit
    status (0 success, 2 bad usage or input)."""
    parser = build_parser()
    args = parser.parse_args(None if argv is None else list(argv))
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
