"""The ``jaxfx`` command.

    jaxfx --version
    jaxfx demo [SCENE] [--out DIR] [--estimator E] [--params FILE] [--ground-truth FILE.npz]
               [--gt-samples N] [--width W --height H]
    jaxfx render SCENE --out DIR [--samples N] [--max-distance D] [--seed S]
    jaxfx fit ...      (jaxfx.fit.command)
    jaxfx report ...   (jaxfx.report)

``cli`` only parses, prints and writes files: the frame is :mod:`jaxfx.pipeline`'s
(:func:`jaxfx.pipeline.evaluate_scene`). Bad input is one line on stderr and exit status 2,
before anything is rendered where it can be checked first (``--out``, counts, seeds), and a
file set is written to a temporary folder renamed into place, so no partial result is left.

Each subcommand is one ``_add_<name>(subparsers)`` function that declares its arguments and
one ``_cmd_<name>(args) -> int`` function that runs it; :func:`main` dispatches.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jaxfx

__all__ = ["main", "build_parser"]

_MAX_SIDE = 16384  # pixels per side; a frame holds at most a quarter of _MAX_SIDE^2 pixels


def _add_render(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "render",
        help="ray-trace a scene's G-buffer and ground-truth AO",
        description=(
            "Ray-trace SCENE (a JSON scene file, a built-in name or random:N) and write DIR/gbuffer.npz "
            "with arrays depth (linear view depth, +inf = sky), normal (view space, facing the "
            "camera), world_normal, position (world), uv, prim_id (-1 = sky), mask, ao "
            "(visibility, 1 = unoccluded) and ao_stderr, plus ao.png, depth.png (near = white, "
            "sky = black) and normal.png ((n + 1) / 2, sky = black). Prints rays per second. "
            'Defaults for --samples, --max-distance and --seed come from the scene\'s "ao" block.'
        ),
    )
    p.add_argument("scene", metavar="SCENE", help="scene JSON path, built-in name or random:N")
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
        if value is not None and not (value > 0 and value < float("inf")):
            print(f"jaxfx {cmd}: --{name.replace('_', '-')} must be a finite number > 0, got {value}", file=sys.stderr)
            return None
    for name in ("width", "height"):
        value = getattr(args, name, None)
        if value is not None and value > _MAX_SIDE:
            print(f"jaxfx {cmd}: --{name} must be <= {_MAX_SIDE} pixels, got {value}", file=sys.stderr)
            return None
    try:
        scene = _resized(load_scene(args.scene), args.width, args.height)
    except UnicodeDecodeError:  # a ValueError: before the general clause
        print(f"jaxfx {cmd}: {args.scene}: not a text (JSON) scene file", file=sys.stderr)
        return None
    except (SceneError, ValueError, OSError) as e:
        print(f"jaxfx {cmd}: {' '.join(str(e).split())}", file=sys.stderr)
        return None
    except RecursionError:
        print(f"jaxfx {cmd}: {args.scene}: the JSON is nested too deeply", file=sys.stderr)
        return None
    except OverflowError as e:
        print(f"jaxfx {cmd}: {args.scene}: a number is out of range ({e})", file=sys.stderr)
        return None
    h, w = scene.shape
    if h * w > _MAX_SIDE * _MAX_SIDE // 4:
        print(f"jaxfx {cmd}: the frame {w}x{h} is too large (at most {_MAX_SIDE**2 // 4} pixels)", file=sys.stderr)
        return None
    return scene


def _cmd_render(args: argparse.Namespace) -> int:
    import jax
    import numpy as np

    from jaxfx.io import write_npz, write_png
    from jaxfx.scene import ambient_occlusion, gbuffer
    from jaxfx.xla import COMPUTE_OPTIONS

    if not _check_out("render", args.out) or not _check_seed("render", args.seed):
        return 2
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
    try:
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
    except ValueError as e:  # the tracer's own checks: one line, nothing written
        print(f"jaxfx render: {' '.join(str(e).split())}", file=sys.stderr)
        return 2

    out = Path(args.out)
    host = {
        k: np.asarray(getattr(gb, k)) for k in ("depth", "normal", "world_normal", "position", "uv", "prim_id", "mask")
    }
    host["ao"], host["ao_stderr"] = np.asarray(ao), np.asarray(err)
    mask = host["mask"]
    depth = host["depth"]
    if mask.any():
        lo, hi = float(depth[mask].min()), float(depth[mask].max())
        shade = 1.0 - (depth - lo) / (hi - lo) if hi > lo else np.ones_like(depth)
    else:
        shade = np.zeros_like(depth)

    def write(d: Path) -> None:
        write_npz(d / "gbuffer.npz", **host)
        write_png(d / "ao.png", host["ao"])
        write_png(d / "depth.png", np.where(mask, shade, 0.0))
        write_png(d / "normal.png", np.where(mask[..., None], 0.5 * (host["normal"] + 1.0), 0.0))

    _write_set(out, write)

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
        help="the main job: G-buffer -> SSAO -> denoise -> composite through the pipeline, against ground-truth AO",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Ray-trace SCENE's G-buffer (a built-in name, random:N or a JSON path; default cornell_box),\n"
            "render the frame through jaxfx.pipeline (textures and decals when the scene has them, SSAO,\n"
            "the bilateral denoiser, the composite) and measure the AO against ground truth: ray-traced,\n"
            "or --ground-truth FILE.npz.\n"
            "Prints each pass's compile time and median run time and the masked RMSE / MAE / bias of raw and\n"
            "denoised AO; writes DIR/color.png, ao_raw.png, ao.png, ao_gt.png, ao_error.png (signed error of\n"
            "the denoised AO, blue = too dark, red = too bright, with a legend), panel.png and summary.json.\n"
            "\n"
            "Reach rule: the ground truth counts occluders within the reach D = the scene's ao.max_distance\n"
            "when it is set, else the estimator's effective radius (radius x radius_multiplier: 1.457 for\n"
            "gtao, 1 for the others) at the default radius 0.15 x the median depth. The estimator's radius\n"
            "follows from D: D / radius_multiplier by default, fraction x D for a --params file (radii in\n"
            "reach units), or --radius R."
        ),
    )
    p.add_argument(
        "scene",
        metavar="SCENE",
        nargs="?",
        default="cornell_box",
        help="built-in name, random:N or JSON path (default cornell_box)",
    )
    p.add_argument("--out", default="out/demo", metavar="DIR", help="output folder (default out/demo)")
    p.add_argument(
        "--estimator",
        default=None,
        help="SSAO estimator: crytek, hemisphere, sao, hbao or gtao (default: the --params file's, else gtao)",
    )
    p.add_argument("--params", default=None, metavar="FILE", help="params JSON (jaxfx fit; 'fitted:NAME' = shipped)")
    p.add_argument(
        "--ground-truth",
        default=None,
        metavar="FILE.npz",
        help="reference AO: an .npz with ao (H, W) and optionally ao_stderr (as jaxfx render writes)",
    )
    p.add_argument(
        "--gt-samples", type=int, default=64, metavar="N", help="ground-truth AO rays per pixel (default 64)"
    )
    p.add_argument("--radius", type=float, default=None, metavar="R", help="SSAO radius in world units (reach rule)")
    p.add_argument("--width", type=int, default=None, help="override the camera's width (pixels)")
    p.add_argument("--height", type=int, default=None, help="override the camera's height (pixels)")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the ground truth")
    p.add_argument("--repeats", type=int, default=5, help="runs per pass (the first after compiling is not timed)")
    p.add_argument("--font", default=None, metavar="FILE", help="TrueType font for text decals (default Pillow's)")
    p.set_defaults(func=_cmd_demo)


def _check_out(cmd: str, out: str) -> bool:
    """True when ``out`` can be (or is) a writable folder; else print one line and return False."""
    from jaxfx.io import output_folder_problem

    problem = output_folder_problem(out)
    if problem is not None:
        print(f"jaxfx {cmd}: --out {out} {problem}", file=sys.stderr)
    return problem is None


def _write_set(out: Path, write) -> None:
    """Write a set of files so that a reader never sees part of it: ``write(tmp_dir)`` fills a
    temporary folder beside ``out``, which is then renamed to ``out`` (or, when ``out`` exists,
    its files are renamed into it one by one; each rename is atomic)."""
    import os
    import shutil
    import tempfile

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        write(tmp)
        if not out.exists():
            os.replace(tmp, out)
            return
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _diverging(err, scale: float):
    """Signed error -> RGB: blue (negative) through white (0) to red (positive) at +-scale."""
    import numpy as np

    t = np.clip(np.asarray(err, np.float64) / scale, -1.0, 1.0)[..., None]
    white = np.ones(3)
    blue, red = np.array([0.23, 0.30, 0.75]), np.array([0.71, 0.02, 0.15])
    return np.where(t < 0, white + (-t) * (blue - white), white + t * (red - white))


def _error_image(err, mask, scale: float):
    """The signed-error map (grey sky) with a colour bar and its labels underneath; small
    frames are enlarged (whole pixels) to at least 192 pixels wide so the labels fit."""
    import numpy as np

    k = max(1, -(-192 // err.shape[1]))
    err = np.repeat(np.repeat(err, k, axis=0), k, axis=1)
    mask = np.repeat(np.repeat(mask, k, axis=0), k, axis=1)
    h, w = err.shape
    img = np.where(mask[..., None], _diverging(err, scale), 0.5)
    bar_h = max(12, h // 8)
    label_h = 12
    bar = _diverging(np.broadcast_to(np.linspace(-scale, scale, w)[None, :], (bar_h, w)), scale)
    legend = np.ones((bar_h + label_h, w, 3))
    legend[:bar_h] = bar
    try:
        from PIL import Image, ImageDraw, ImageFont

        canvas = Image.fromarray((legend * 255).round().astype(np.uint8))
        draw = ImageDraw.Draw(canvas)
        font = ImageFont.load_default()
        for text, x, anchor in ((f"-{scale:.2g}", 1, "la"), ("0", w // 2, "ma"), (f"+{scale:.2g}", w - 1, "ra")):
            draw.text((x, bar_h), text, fill=(0, 0, 0), font=font, anchor=anchor)
        legend = np.asarray(canvas, np.float64) / 255.0
    except ImportError:  # no labels without Pillow; summary.json has the range
        pass
    return np.concatenate([img, legend], axis=0)


def _jsonable(params) -> dict:
    import jax
    import numpy as np

    out = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(params)[0]:
        v = np.asarray(leaf)
        out[jax.tree_util.keystr(path).lstrip(".")] = v.tolist() if v.ndim else float(v)
    return out


def _cmd_demo(args: argparse.Namespace) -> int:
    import json

    import numpy as np

    from jaxfx import pipeline
    from jaxfx.effects import ssao
    from jaxfx.io import read_npz, write_png

    if args.estimator is not None and args.estimator not in ssao.ESTIMATORS:
        print(f"jaxfx demo: --estimator must be one of {ssao.ESTIMATORS}, got {args.estimator!r}", file=sys.stderr)
        return 2
    if not _check_out("demo", args.out) or not _check_seed("demo", args.seed):
        return 2
    scene = _checked_scene("demo", args, counts=("gt_samples", "width", "height", "repeats"), lengths=("radius",))
    if scene is None:
        return 2
    try:
        params = None
        if args.params is not None:
            from jaxfx.effects.paramfile import load_params

            params = load_params(args.params, estimator=args.estimator)
        estimator = args.estimator or (params["estimator"] if params else "gtao")
        gt = None
        if args.ground_truth is not None:
            try:
                gt = dict(read_npz(args.ground_truth))
            except (OSError, ValueError) as e:
                raise ValueError(f"--ground-truth {args.ground_truth}: cannot read it as .npz: {e}") from None
            if "ao" not in gt:
                raise ValueError(f"--ground-truth {args.ground_truth} has no 'ao' array (it has {sorted(gt)})")
            if gt["ao"].shape != scene.shape:
                raise ValueError(
                    f"--ground-truth {args.ground_truth}: ao is {gt['ao'].shape}, the frame (H, W) is {scene.shape}"
                )
            gt["source"] = args.ground_truth
        h, w = scene.shape
        print(f"jaxfx demo: {args.scene} {w}x{h}, {estimator}", flush=True)
        ev = pipeline.evaluate_scene(
            scene,
            estimator=estimator,
            params=params,
            radius=args.radius,
            ground_truth=gt,
            gt_samples=args.gt_samples,
            seed=args.seed,
            repeats=args.repeats,
            font=args.font,
        )
    except (ValueError, ImportError) as e:
        print(f"jaxfx demo: {' '.join(str(e).split())}", file=sys.stderr)
        return 2

    img = ev.images
    mask = img["mask"]
    gt_text = f"ground truth {ev.gt_samples} rays/pixel" if ev.gt_source == "traced" else f"ground truth {ev.gt_source}"
    print(f"radius {ev.radius:.4g}, reach {ev.reach:.4g} (world units), {gt_text}, denoise {ev.config.denoise}")
    print(f"{'pass':<30} {'compile s':>9} {'run ms':>9}")
    for name, c, r in ev.timings:
        print(f"{name:<30} {c:>9.2f} {r * 1e3:>9.2f}")
    print(f"{'AO vs ground truth':<30} {'RMSE':>9} {'MAE':>9} {'bias':>9}")
    for tag in ("raw", "denoised"):
        e = ev.errors[tag]
        print(f"{tag:<30} {e['rmse']:>9.4f} {e['mae']:>9.4f} {e['bias']:>+9.4f}")
    print(f"{'ground truth std. error (RMS)':<30} {ev.gt_stderr_rms:>9.4f}")

    err = img["ao"] - img["ao_gt"]
    scale = float(max(0.05, np.max(np.abs(err[mask])) if mask.any() else 0.05))
    summary = {
        "scene": args.scene,
        "width": w,
        "height": h,
        "estimator": estimator,
        "params_file": args.params,
        "params": _jsonable(ev.params),
        "config": {k: v for k, v in vars(ev.config).items() if k != "ssao_options"},
        "radius": ev.radius,
        "reach": ev.reach,
        "ground_truth": {"source": ev.gt_source, "samples": ev.gt_samples, "stderr_rms": ev.gt_stderr_rms},
        "passes": [{"name": n, "compile_s": c, "run_ms": r * 1e3} for n, c, r in ev.timings],
        "frame_ms": ev.timings[-1 if ev.gt_source != "traced" else -2][2] * 1e3,
        "errors": ev.errors,
        "error_map_range": [-scale, scale],
    }

    def grey(a):
        return np.repeat(np.asarray(a)[..., None], 3, axis=-1)

    def write(d: Path) -> None:
        write_png(d / "color.png", np.clip(img["color"], 0, 1))
        write_png(d / "ao_raw.png", img["ao_raw"])
        write_png(d / "ao.png", img["ao"])
        write_png(d / "ao_gt.png", img["ao_gt"])
        write_png(d / "ao_error.png", _error_image(err, mask, scale))
        panel = [np.clip(img["color"], 0, 1), grey(img["ao_raw"]), grey(img["ao"]), grey(img["ao_gt"])]
        panel.append(np.where(mask[..., None], _diverging(err, scale), 0.5))
        write_png(d / "panel.png", np.concatenate(panel, axis=1))
        (d / "summary.json").write_text(json.dumps(summary, indent=1))

    _write_set(Path(args.out), write)
    out = Path(args.out)
    print(f"wrote {out / 'color.png'}, ao_raw.png, ao.png, ao_gt.png, ao_error.png, panel.png, summary.json")
    return 0


def _check_seed(cmd: str, seed) -> bool:
    if seed is not None and not 0 <= seed < 2**63:
        print(f"jaxfx {cmd}: --seed must be in [0, 2**63), got {seed}", file=sys.stderr)
        return False
    return True


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its usage errors on one line (the command's contract for bad
    input: one line on stderr and exit status 2), pointing at ``--help``."""

    def error(self, message: str):  # noqa: D102 (argparse's hook)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``jaxfx`` argument parser with every subcommand registered."""
    parser = _Parser(prog="jaxfx", description="Screen-space rendering effects in JAX.")
    parser.add_argument("--version", action="version", version=f"jaxfx {jaxfx.__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_demo(subparsers)
    _add_render(subparsers)
    from jaxfx.fit.command import add_fit_parser  # optimistix: imported when the parser is built
    from jaxfx.report import add_report_parser

    add_fit_parser(subparsers)
    add_report_parser(subparsers)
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
