"""LIBERO render cost on CPU: standard vs lite assets, side by side, and how much the images change.

    python benchmarks/bench_libero_render.py [--scenes libero_spatial:0,libero_object:0,libero_goal:0]
        [--sizes 64,128] [--steps 40] [--every 2] [--json docs/libero/render_bench.json]
        [--png-dir docs/libero] [--breakdown]
        [--lite "lite=;lite_fine=min_faces=2000,max_error=0.003;lite_tex256=texture_max=256"]

For each scene and image size, these envs (cameras agentview + robot0_eye_in_hand) are built and
stepped in lock step with the same actions from the same LIBERO init state, one step of each in turn,
so that load on a shared machine hits all of them alike (ratios are what to read):

  standard      standard assets, robosuite's render settings (``fast_render`` off: shadows,
                reflections, skybox, 4x MSAA)
  fast          standard assets, ``uvt.sim.env.apply_fast_render`` (the project default today)
  lite          lite assets (``uvt.sim.libero.lite.LiteSettings()``), fast render
  lite_fine     lite assets with gentler decimation (meshes <= 2000 faces kept, error <= 0.3%)
  lite_tex256   lite assets with textures capped at 256 px, fast render
  lite_1cam     lite assets, fast render, agentview only
(the lite variants are set with ``--lite``; ``lite_1cam`` uses the first one).

plus a physics-only env (no renderer) per scene. Reported per mode: median seconds per step, env build
seconds, mesh triangles one camera pass draws. Every step checks that qpos is bit-identical across all
modes (render settings and visual meshes must not touch physics). Images: every ``--every``-th step,
mean absolute difference (0-255), PSNR, SSIM and the share of pixels off by more than 64 levels, of
each camera against ``fast`` (and ``standard`` vs ``fast`` for scale). A side-by-side PNG
(fast | lite | 4x |diff|) per scene goes to ``--png-dir``.
``--breakdown`` adds per-camera render milliseconds for each of robosuite's costly flags alone.

GL note: robosuite does not make an env's GL context current before rendering, so with several envs in
one process each render must be preceded by ``make_current`` (done here); otherwise an env silently
renders with another env's uploaded meshes.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from uvt.sim.libero import lite  # noqa: E402

CAMERAS = ("agentview", "robot0_eye_in_hand")
DEFAULT_LITE = "lite=;lite_fine=min_faces=2000,max_error=0.003;lite_tex256=texture_max=256"


def parse_variants(spec: str) -> dict[str, lite.LiteSettings]:
    """``name=key=value,key=value;name2=...`` -> LiteSettings per name (empty: the defaults)."""
    out = {}
    for part in filter(None, spec.split(";")):
        name, _, kv = part.partition("=")
        kw = {}
        for item in filter(None, kv.split(",")):
            k, _, v = item.partition("=")
            kw[k] = int(v) if v.isdigit() else (v == "True" if v in ("True", "False") else float(v))
        out[name.strip()] = lite.LiteSettings(**kw)
    if not out:
        raise ValueError("--lite names no variant")
    return out


# -- image metrics (numpy/cv2; scikit-image is not a dependency) ----------------------------------
def mad(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.float64) - b.astype(np.float64)).mean())


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean())
    return math.inf if mse == 0 else 10.0 * math.log10(255.0 ** 2 / mse)


def frac_off(a: np.ndarray, b: np.ndarray, level: int = 64) -> float:
    """Fraction of pixels with some channel off by more than ``level``: a moved or missing object
    shows up here even when it is too small to move the mean."""
    d = np.abs(a.astype(np.int16) - b.astype(np.int16)).max(axis=-1)
    return float((d > level).mean())


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """SSIM (Wang et al. 2004): 11x11 Gaussian window, sigma 1.5, K = (0.01, 0.03), per channel, averaged."""
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    x, y = a.astype(np.float64), b.astype(np.float64)

    def blur(z):
        return cv2.GaussianBlur(z, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)

    mx, my = blur(x), blur(y)
    sxx, syy, sxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    return float(s.mean())


# -- envs ------------------------------------------------------------------------------------------
gl_current = lite.gl_current


def build(mode: str, suite: str, task: int, size: int, assets: dict):
    t = time.perf_counter()
    cams = CAMERAS[:1] if mode == "lite_1cam" else CAMERAS
    if mode in ("standard", "fast", "physics"):
        env, init = lite.libero_env(suite, task, image_size=size, cameras=cams, render=mode != "physics",
                                    fast_render=mode == "fast")
    else:
        with lite.lite_assets(assets[next(iter(assets))] if mode == "lite_1cam" else assets[mode]):
            env, init = lite.libero_env(suite, task, image_size=size, cameras=cams, fast_render=True)
    return env, init, time.perf_counter() - t


def actions(n: int, seed: int = 0) -> np.ndarray:
    """A smooth reach-down / close / lift-and-swing path (OSC_POSE deltas), so both cameras see change."""
    rng = np.random.default_rng(seed)
    out = np.zeros((n, 7))
    for t in range(n):
        ph = t / max(n - 1, 1)
        out[t, 0] = 0.4 * math.sin(2 * math.pi * ph)
        out[t, 1] = 0.4 * math.cos(2 * math.pi * ph)
        out[t, 2] = -0.6 if ph < 0.5 else 0.6
        out[t, 5] = 0.3 * math.sin(4 * math.pi * ph)
        out[t, 6] = -1.0 if ph < 0.5 else 1.0
    out[:, :6] += rng.normal(0, 0.05, (n, 6))
    return np.clip(out, -1, 1)


def faces(env) -> int | None:
    return lite.rendered_mesh_faces(env.env.sim) if env.env.sim._render_context_offscreen is not None else None


def run_scene(suite: str, task: int, sizes: list[int], steps: int, every: int, assets: dict,
              png_dir: Path | None, breakdown: bool) -> dict:
    acts = actions(steps)
    modes = ["standard", "fast", *assets, "lite_1cam"]
    first = next(iter(assets))
    res: dict = {"suite": suite, "task": task, "sizes": {}}
    # physics only: no renderer at all
    env, init, tb = build("physics", suite, task, 64, assets)
    lite.reset_to_init(env, init[0])
    dt = []
    for a in acts:
        t = time.perf_counter()
        env.step(a)
        dt.append(time.perf_counter() - t)
    res["physics_step_s"] = statistics.median(dt[2:])
    res["physics_build_s"] = tb
    q_phys = env.env.sim.data.qpos.copy()
    env.close()
    for size in sizes:
        envs, row = {}, {}
        for mode in modes:
            env, init, tb = build(mode, suite, task, size, assets)
            envs[mode] = env
            row[mode] = {"build_s": tb, "faces_per_camera_pass": faces(env), "cameras": 1 if mode == "lite_1cam" else 2}
        obs, dts = {}, {m: [] for m in modes}
        for m, env in envs.items():
            obs[m] = lite.reset_to_init(env, init[0])  # seeded: LIBERO re-places fixtures on reset
        metrics = {f"{a}_vs_fast": {c: {"mad": [], "psnr": [], "ssim": [], "off64": []} for c in CAMERAS}
                   for a in (*assets, "standard")}
        pair = {}
        for i, a in enumerate(acts):
            for m, env in envs.items():
                gl_current(env)
                t = time.perf_counter()
                obs[m], *_ = env.step(a)
                dts[m].append(time.perf_counter() - t)
            q = {m: env.env.sim.data.qpos.copy() for m, env in envs.items()}
            for m in modes:
                if not np.array_equal(q[m], q["fast"]):
                    raise AssertionError(f"{suite} {size}px step {i}: qpos of {m} differs from fast "
                                         f"(max |dq| {np.abs(q[m] - q['fast']).max():.3g}): physics changed")
            if i % every == every - 1:
                for key in metrics:
                    x, y = key.split("_vs_")
                    for c in CAMERAS:
                        ia, ib = obs[x][f"{c}_image"], obs[y][f"{c}_image"]
                        metrics[key][c]["mad"].append(mad(ia, ib))
                        metrics[key][c]["psnr"].append(psnr(ia, ib))
                        metrics[key][c]["ssim"].append(ssim(ia, ib))
                        metrics[key][c]["off64"].append(frac_off(ia, ib))
            if i == steps // 2:
                pair = {m: {c: obs[m][f"{c}_image"].copy() for c in CAMERAS} for m in ("fast", first)}
                pair["lite_name"] = first
        if not np.array_equal(q["fast"], q_phys):
            raise AssertionError(f"{suite}: rendered and physics-only runs end in different states")
        for m in modes:
            row[m]["step_s"] = statistics.median(dts[m][2:])  # first steps include lazy GL set-up
        summary = {}
        for key, per_cam in metrics.items():
            summary[key] = {c: {"mad_mean": float(np.mean(v["mad"])), "mad_max": float(np.max(v["mad"])),
                                "psnr_mean": _finite_mean(v["psnr"]), "psnr_min": _finite(min(v["psnr"])),
                                "ssim_mean": float(np.mean(v["ssim"])), "ssim_min": float(np.min(v["ssim"])),
                                "off64_mean": float(np.mean(v["off64"])), "off64_max": float(np.max(v["off64"])),
                                "n_states": len(v["mad"])} for c, v in per_cam.items()}
        res["sizes"][str(size)] = {"modes": row, "images": summary}
        if breakdown:
            res["sizes"][str(size)]["render_ms_per_camera"] = render_breakdown(envs["fast"], envs[first], size)
        if png_dir is not None and size == max(sizes) and pair:
            save_pair(pair, png_dir / f"lite_{suite}_{task}_{size}px.png")
            res["png"] = str(png_dir / f"lite_{suite}_{task}_{size}px.png")
        for env in envs.values():
            gl_current(env)
            env.close()
    return res


def _finite(x: float) -> float | None:
    return None if math.isinf(x) else float(x)


def _finite_mean(v: list[float]) -> float | None:
    f = [x for x in v if not math.isinf(x)]
    return float(np.mean(f)) if f else None


def save_pair(pair: dict, path: Path) -> None:
    """Rows: cameras. Columns: fast (standard assets) | lite | 4x |difference|."""
    rows = []
    for c in CAMERAS:
        a, b = pair["fast"][c], pair[pair["lite_name"]][c]
        d = np.clip(np.abs(a.astype(np.int16) - b.astype(np.int16)) * 4, 0, 255).astype(np.uint8)
        rows.append(np.hstack([a, b, d]))
    img = np.vstack(rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def render_breakdown(fast_env, lite_env, size: int, reps: int = 15) -> dict:
    """Per-camera render ms (median, interleaved) with each of robosuite's costly settings alone."""
    import mujoco

    F = mujoco.mjtRndFlag
    configs = {"fast": (0, 0, 0, 0), "shadows": (1, 0, 0, 0), "reflection": (0, 1, 0, 0),
               "msaa4": (0, 0, 0, 4), "robosuite_default": (1, 1, 1, 4)}

    def set_cfg(env, shadow, refl, sky, ms):
        ctx = env.env.sim._render_context_offscreen
        ctx.gl_ctx.make_current()
        ctx.scn.flags[F.mjRND_SHADOW] = shadow
        ctx.scn.flags[F.mjRND_REFLECTION] = refl
        ctx.scn.flags[F.mjRND_SKYBOX] = sky
        q = env.env.sim.model.vis.quality
        if q.offsamples != ms:
            q.offsamples = ms
            ctx.con.free()
            ctx._set_mujoco_context_and_buffers()

    def once(env, cam):
        gl_current(env)
        t = time.perf_counter()
        env.env.sim.render(width=size, height=size, camera_name=cam)
        return time.perf_counter() - t

    out = {}
    for name, cfg in configs.items():
        for env in (fast_env, lite_env):
            set_cfg(env, *cfg)
        samples = {"standard_assets": [], "lite": []}
        for r in range(reps + 1):
            for cam in CAMERAS:
                a, b = once(fast_env, cam), once(lite_env, cam)
                if r:
                    samples["standard_assets"].append(a)
                    samples["lite"].append(b)
        out[name] = {k: round(1000 * statistics.median(v), 2) for k, v in samples.items()}
    for env in (fast_env, lite_env):
        set_cfg(env, 0, 0, 0, 0)
    return out


def table(results: list[dict]) -> str:
    lines = ["| scene | px | mode | cameras | faces/camera pass | s/step | x vs fast | env build s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in results:
        name = f"{r['suite']}:{r['task']}"
        for size, s in r["sizes"].items():
            base = s["modes"]["fast"]["step_s"]
            for m, v in s["modes"].items():
                lines.append(f"| {name} | {size} | {m} | {v['cameras']} | {v['faces_per_camera_pass']:,} | "
                             f"{v['step_s']:.3f} | {base / v['step_s']:.2f} | {v['build_s']:.1f} |")
        lines.append(f"| {name} | - | physics only | 0 | 0 | {r['physics_step_s']:.3f} | "
                     f"{r['sizes'][next(iter(r['sizes']))]['modes']['fast']['step_s'] / r['physics_step_s']:.2f} | "
                     f"{r['physics_build_s']:.1f} |")
    lines += ["", "| scene | px | pair | camera | MAD mean (max) | PSNR dB mean (min) | SSIM mean (min) "
              "| % px off >64 mean (max) |", "|---|---|---|---|---|---|---|---|"]
    for r in results:
        for size, s in r["sizes"].items():
            for pair, cams in s["images"].items():
                for c, v in cams.items():
                    p = "inf" if v["psnr_mean"] is None else f"{v['psnr_mean']:.1f}"
                    pm = "inf" if v["psnr_min"] is None else f"{v['psnr_min']:.1f}"
                    lines.append(f"| {r['suite']}:{r['task']} | {size} | {pair.replace('_vs_', ' vs ')} | {c} | "
                                 f"{v['mad_mean']:.2f} ({v['mad_max']:.2f}) | {p} ({pm}) | "
                                 f"{v['ssim_mean']:.4f} ({v['ssim_min']:.4f}) | "
                                 f"{100 * v['off64_mean']:.2f} ({100 * v['off64_max']:.2f}) |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenes", default="libero_spatial:0,libero_object:0,libero_goal:0")
    ap.add_argument("--sizes", default="64,128")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--every", type=int, default=2, help="compare images every N-th step")
    ap.add_argument("--json", default="docs/libero/render_bench.json")
    ap.add_argument("--png-dir", default="docs/libero")
    ap.add_argument("--breakdown", action="store_true", help="per-flag render ms (renders only)")
    ap.add_argument("--lite", default=DEFAULT_LITE,
                    help="lite variants: name=k=v,k=v;name2=... (first: lite_1cam, PNG)")
    ap.add_argument("--cache-root", default=None, help="artifact cache for the lite trees (default $UVT_CACHE)")
    args = ap.parse_args(argv)
    scenes = [(s.split(":")[0], int(s.split(":")[1]) if ":" in s else 0) for s in args.scenes.split(",")]
    sizes = [int(x) for x in args.sizes.split(",")]
    if args.steps < 4 or args.every < 1:
        ap.error("--steps must be >= 4 and --every >= 1")
    variants = parse_variants(args.lite)
    if {"standard", "fast", "physics", "lite_1cam"} & set(variants):
        ap.error("--lite names must not be standard, fast, physics or lite_1cam")
    t0 = time.perf_counter()
    assets = {name: lite.build_lite_assets(st, cache_root=args.cache_root) for name, st in variants.items()}
    lite_build_s = time.perf_counter() - t0
    results = []
    for suite, task in scenes:
        print(f"[bench] {suite}:{task} ...", file=sys.stderr, flush=True)
        results.append(run_scene(suite, task, sizes, args.steps, args.every, assets,
                                 Path(args.png_dir) if args.png_dir else None, args.breakdown))
    out = {"command": ("python benchmarks/bench_libero_render.py "
                       + " ".join(argv if argv is not None else sys.argv[1:])),
           "steps": args.steps, "every": args.every, "cameras": list(CAMERAS),
           "lite_settings": {k: v.settings.as_dict() for k, v in assets.items()},
           "lite_stats": {k: json.loads((v.path / "stats.json").read_text()) for k, v in assets.items()},
           "lite_tree_build_or_load_s": lite_build_s, "gl_renderer": gl_renderer(), "results": results}
    for v in out["lite_stats"].values():
        v.pop("xml_errors", None)
    print(table(results))
    if args.breakdown:
        for r in results:
            for size, s in r["sizes"].items():
                print(f"\nrender ms per camera, {r['suite']}:{r['task']} {size}px: "
                      f"{json.dumps(s['render_ms_per_camera'])}")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


def gl_renderer() -> str:
    """The GL renderer string (llvmpipe on CPU), from a throwaway MuJoCo context."""
    try:
        import mujoco
        from OpenGL import GL

        gl = mujoco.GLContext(64, 64)
        gl.make_current()
        s = f"{GL.glGetString(GL.GL_RENDERER).decode()} / {GL.glGetString(GL.GL_VERSION).decode()}"
        gl.free()
        return s
    except Exception as e:  # reporting only
        return f"unknown ({e})"


if __name__ == "__main__":
    sys.exit(main())
