"""Lite render mode for LIBERO (uvt.sim.libero.lite).

Fast unit tests run on synthetic asset trees (a dense UV sphere as a LIBERO-style triangle-soup .msh);
the scene test builds the real lite tree and one libero_spatial scene in standard and lite mode and
is skipped where LIBERO or its assets are not installed.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("meshoptimizer")

from uvt.sim.libero import lite
from uvt.sim.libero.assets import LiberoSetupError

SRC = Path(lite.__file__).resolve().parents[3]  # .../src, for subprocesses


# -- synthetic meshes and trees ------------------------------------------------------------------
def uv_sphere(n_lat: int = 48, n_lon: int = 64, r: float = 0.05) -> lite.Mesh:
    """A closed sphere as LIBERO stores meshes: a triangle soup with per-corner uvs."""
    th = np.linspace(0, np.pi, n_lat + 1)
    ph = np.linspace(0, 2 * np.pi, n_lon + 1)
    T, P = np.meshgrid(th, ph, indexing="ij")
    pos = np.stack([r * np.sin(T) * np.cos(P), r * np.sin(T) * np.sin(P), r * np.cos(T)], -1).reshape(-1, 3)
    uv = np.stack([P / (2 * np.pi), T / np.pi], -1).reshape(-1, 2)
    idx = lambda i, j: i * (n_lon + 1) + j  # noqa: E731
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            if i > 0:
                faces.append((a, b, d))
            if i < n_lat - 1:
                faces.append((b, c, d))
    f = np.asarray(faces)
    corners = f.reshape(-1)
    return lite.Mesh(pos[corners].astype(np.float32), np.arange(len(corners)).reshape(-1, 3),
                     uv[corners].astype(np.float32))


OBJECT_XML = """<mujoco model="ball">
  <asset>
    <texture file="tex.png" name="tex-ball" type="2d"/>
    <material name="ball" texture="tex-ball"/>
    <material name="plain" rgba="1 0 0 1"/>
    <mesh file="visual/ball_vis.msh" name="ball_vis"/>
    <mesh file="ball_col.stl" name="ball_col"/>
    <mesh file="visual/shared.msh" name="shared"/>
  </asset>
  <default><default class="vis"><geom contype="0" conaffinity="0" group="1"/></default></default>
  <worldbody><body><body name="object">
    <geom type="mesh" mesh="ball_vis" contype="0" conaffinity="0" group="1" material="ball"/>
    <geom type="mesh" mesh="ball_col" group="0"/>
    <geom type="mesh" mesh="shared" class="vis" material="plain"/>
    <geom type="mesh" mesh="shared" group="0"/>
  </body></body></worldbody>
</mujoco>
"""


def make_tree(root: Path) -> Path:
    """A minimal LIBERO-shaped tree: scenes/, one object with a dense visual mesh (textured), a dense
    collision mesh, and a mesh used by a visual and a collision geom (must stay untouched)."""
    import cv2

    obj = root / "stable_scanned_objects" / "ball"
    (obj / "visual").mkdir(parents=True)
    (root / "scenes").mkdir()
    (root / "scenes" / "empty.xml").write_text("<mujoco><worldbody/></mujoco>\n")
    (obj / "ball.xml").write_text(OBJECT_XML)
    s = uv_sphere()
    lite.write_msh(obj / "visual" / "ball_vis.msh", s)
    lite.write_msh(obj / "visual" / "shared.msh", s)
    lite.write_stl(obj / "ball_col.stl", lite.Mesh(s.pos, s.faces))
    cv2.imwrite(str(obj / "tex.png"), np.full((64, 32, 3), 128, np.uint8))
    return root


def digest(root: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        h.update(str(p.relative_to(root)).encode())
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


SETTINGS = lite.LiteSettings(robot=False, texture_max=16)


# -- unit tests -------------------------------------------------------------------------------------
def test_mesh_formats_round_trip(tmp_path):
    s = uv_sphere(8, 12)
    lite.write_msh(tmp_path / "a.msh", s)
    m = lite.read_msh(tmp_path / "a.msh")
    assert np.array_equal(m.pos, s.pos) and np.array_equal(m.uv, s.uv) and np.array_equal(m.faces, s.faces)
    welded = lite.load_mesh(tmp_path / "a.msh", keep_uv=True)
    lite.write_obj(tmp_path / "a.obj", welded)
    o = lite.read_obj(tmp_path / "a.obj")
    assert len(o.faces) == len(welded.faces) and np.allclose(o.pos[o.faces], welded.pos[welded.faces], atol=1e-7)
    assert np.allclose(o.uv[o.faces], welded.uv[welded.faces], atol=1e-7)
    lite.write_stl(tmp_path / "a.stl", welded)
    t = lite.read_stl(tmp_path / "a.stl")
    assert len(t.faces) == len(welded.faces) and t.uv is None
    (tmp_path / "bad.msh").write_bytes(b"\x01\x00\x00\x00" * 4)
    with pytest.raises(ValueError, match="not a valid .msh"):
        lite.read_msh(tmp_path / "bad.msh")


def test_decimate_keeps_original_vertices_and_uvs():
    s = uv_sphere()
    m = lite._weld(s.pos, s.uv, s.faces)
    out = lite.decimate(m, lite.LiteSettings(face_ratio=0.1, min_faces=100, max_error=0.05))
    assert 0 < len(out.faces) <= 0.15 * len(m.faces)
    # meshoptimizer collapses onto existing vertices: every (pos, uv) pair is an original one
    orig = {tuple(r) for r in np.hstack([m.pos, m.uv]).tolist()}
    assert all(tuple(r) in orig for r in np.hstack([out.pos, out.uv]).tolist())
    t = uv_sphere(6, 8)
    small = lite._weld(t.pos, t.uv, t.faces)
    assert lite.decimate(small, lite.LiteSettings(min_faces=500)) is small  # below min_faces: untouched


def test_settings_are_validated():
    for bad in (dict(face_ratio=0), dict(face_ratio=1.5), dict(min_faces=2), dict(max_error=0), dict(texture_max=4)):
        with pytest.raises(ValueError):
            lite.LiteSettings(**bad)


def test_scan_only_visual_only_meshes_are_decimatable(tmp_path):
    root = make_tree(tmp_path / "src")
    scan = lite.scan_tree(root)
    obj = (root / "stable_scanned_objects" / "ball").resolve()
    assert scan.decimatable() == {obj / "visual" / "ball_vis.msh": True}  # textured use: uvs kept
    assert obj / "ball_col.stl" in scan.other and obj / "visual" / "shared.msh" in scan.other


def test_scan_leaves_alone_a_mesh_name_used_from_another_file(tmp_path):
    root = make_tree(tmp_path / "src")
    # a file using "ball_vis" for collision without defining it (as an <include> would): unknowable
    (root / "scenes" / "uses.xml").write_text('<mujoco><worldbody><geom type="mesh" mesh="ball_vis"/>'
                                               '</worldbody></mujoco>\n')
    assert lite.scan_tree(root).decimatable() == {}


def test_build_decimates_visual_meshes_only_and_leaves_sources_alone(tmp_path):
    root = make_tree(tmp_path / "src")
    before = digest(root)
    assets = lite.build_lite_assets(SETTINGS, cache_root=tmp_path / "cache", libero_tree=root)
    assert digest(root) == before  # the source tree is only read
    out = assets.libero_root / "assets" / "stable_scanned_objects" / "ball"
    assert not (out / "visual" / "ball_vis.msh").is_symlink()
    assert len(lite.read_msh(out / "visual" / "ball_vis.msh").faces) < 0.2 * len(uv_sphere().faces)
    for kept in ("ball_col.stl", "visual/shared.msh", "ball.xml"):  # collision, mixed use, XML: links
        assert ((out / kept).is_symlink()
                and (out / kept).resolve() == (root / "stable_scanned_objects/ball" / kept).resolve())
    assert (assets.libero_root / "assets" / "scenes").is_symlink()  # untouched dirs are one link
    import cv2

    assert cv2.imread(str(out / "tex.png")).shape == (16, 8, 3)  # texture_max: 64x32 -> 16x8
    stats = json.loads((assets.path / "stats.json").read_text())
    assert stats["meshes"] == 1 and stats["textures"] == 1 and stats["faces_out"] < stats["faces_in"]
    assert assets.meta["settings"] == SETTINGS.as_dict()
    # cached: the same settings find the same tree; other settings are another key
    assert lite.find_lite_assets(SETTINGS, cache_root=tmp_path / "cache", libero_tree=root) == assets
    other = lite.LiteSettings(robot=False, face_ratio=0.5)
    assert lite.find_lite_assets(other, cache_root=tmp_path / "cache", libero_tree=root) is None


def test_killed_build_is_not_taken_as_finished(tmp_path):
    root = make_tree(tmp_path / "src")
    cache = tmp_path / "cache"
    # A build that dies (SIGKILL, no cleanup) in the middle of transforming meshes.
    code = textwrap.dedent(f"""
        import os, signal
        from uvt.sim.libero import lite
        def die(*a, **k):
            os.kill(os.getpid(), signal.SIGKILL)
        lite.decimate = die
        lite.build_lite_assets(lite.LiteSettings(robot=False, texture_max=16), cache_root={str(cache)!r},
                               libero_tree={str(root)!r})
    """)
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(SRC)},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    stage = cache / lite.STAGE
    assert [p.name for p in stage.iterdir() if p.name.startswith(".tmp-")], "the partial build should be left"
    assert not [p for p in stage.iterdir() if not p.name.startswith(".")], "no finished-looking directory"
    assert lite.find_lite_assets(SETTINGS, cache_root=cache, libero_tree=root) is None
    partial = next(p for p in stage.iterdir() if p.name.startswith(".tmp-"))
    with pytest.raises(FileNotFoundError, match="not a finished lite tree"):
        lite.activate(lite._as_lite(partial, SETTINGS))
    # the next build cleans the leftover and finishes
    assets = lite.build_lite_assets(SETTINGS, cache_root=cache, libero_tree=root)
    assert (assets.path / "meta.json").is_file()
    assert not [p for p in stage.iterdir() if p.name.startswith(".tmp-")]


def test_import_changes_nothing():
    """Importing the module must not import LIBERO/robosuite or patch anything (off by default)."""
    code = ("import sys; import uvt.sim.libero.lite as l; "
            "print([k for k in sys.modules if k.split('.')[0] in ('libero', 'robosuite', 'mujoco')], l.active())")
    r = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONPATH": str(SRC)},
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "[] None"


# -- the real thing: a LIBERO scene, standard vs lite ----------------------------------------------
def _libero_ready() -> bool:
    try:
        lite.libero_asset_root()   # the offline setup, before LIBERO's first import
        import libero.libero  # noqa: F401

        return True
    except (ImportError, LiberoSetupError):
        return False


libero_only = pytest.mark.skipif(not _libero_ready(), reason="LIBERO (rpent-libero) or its assets not installed")

# Thresholds, from docs/libero_render.md (libero_spatial:0, 64 px, 20 states): lite vs standard
# assets has MAD <= 2.14, SSIM >= 0.966 and <= 0.44% of pixels off by more than 64 levels per camera,
# while fast_render itself (our default today) moves the image by MAD up to 5 (SSIM 0.87) from
# robosuite's render. Another init state of the same scene (objects a few cm apart) gives MAD 3.15,
# SSIM 0.885 and 1.7% such pixels on agentview; the test checks that this control fails the
# thresholds, so they are not blind to a moved or missing object.
MAX_MAD, MIN_SSIM, MAX_OFF64 = 3.0, 0.93, 0.01


@libero_only
def test_libero_scene_lite_vs_standard(tmp_path):
    import robosuite.models

    sys.path.insert(0, str(SRC.parent / "benchmarks"))
    from bench_libero_render import actions, frac_off, mad, ssim

    orig_rs = robosuite.models.assets_root
    assets = lite.build_lite_assets(lite.LiteSettings(), cache_root=tmp_path / "cache")
    std, init = lite.libero_env("libero_spatial", 0, image_size=64)
    mods, bbd = lite._libero_modules()
    std_paths = [m.absolute_path for m in mods], bbd.DIR_PATH  # the standard lookup in force
    with lite.lite_assets(assets):
        assert robosuite.models.assets_root == str(assets.robosuite_root)
        lt, _ = lite.libero_env("libero_spatial", 0, image_size=64)
    assert lite.active() is None
    # deactivated: the standard lookup is back and a standard env reads no lite file
    assert robosuite.models.assets_root == orig_rs
    assert ([m.absolute_path for m in mods], bbd.DIR_PATH) == std_paths
    again, _ = lite.libero_env("libero_spatial", 0, image_size=64)
    # robosuite's own model XML (sim.model.get_xml() is MuJoCo's *last compiled* model, any env's)
    for env, is_lite in ((std, False), (again, False), (lt, True)):
        assert (str(assets.path) in env.env.model.get_xml()) == is_lite

    f_std, f_lite = lite.rendered_mesh_faces(std.env.sim), lite.rendered_mesh_faces(lt.env.sim)
    assert f_lite < 0.25 * f_std, (f_std, f_lite)
    m0, m1 = std.env.sim.model._model, lt.env.sim.model._model
    for k in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "geom_size", "geom_friction", "dof_M0"):
        if k == "geom_size":  # visual geoms' sizes are mesh bounds; collision geoms must match
            col = (m0.geom_contype != 0) | (m0.geom_conaffinity != 0)
            assert np.array_equal(m0.geom_size[col], m1.geom_size[col])
        else:
            assert np.array_equal(getattr(m0, k), getattr(m1, k)), k

    obs = {n: lite.reset_to_init(e, init[0]) for n, e in (("std", std), ("lite", lt))}
    worst_mad, worst_ssim, worst_off = 0.0, 1.0, 0.0
    for i, a in enumerate(actions(12)):
        for n, e in (("std", std), ("lite", lt)):
            lite.gl_current(e)
            obs[n], *_ = e.step(a)
        assert np.array_equal(std.env.sim.data.qpos, lt.env.sim.data.qpos), f"qpos differs at step {i}"
        assert np.array_equal(std.env.sim.data.qvel, lt.env.sim.data.qvel), f"qvel differs at step {i}"
        if i % 3 == 2:
            for cam in ("agentview_image", "robot0_eye_in_hand_image"):
                worst_mad = max(worst_mad, mad(obs["std"][cam], obs["lite"][cam]))
                worst_ssim = min(worst_ssim, ssim(obs["std"][cam], obs["lite"][cam]))
                worst_off = max(worst_off, frac_off(obs["std"][cam], obs["lite"][cam]))
    assert worst_mad < MAX_MAD and worst_ssim > MIN_SSIM and worst_off < MAX_OFF64, (worst_mad, worst_ssim, worst_off)
    # control: another init state of the standard scene fails the thresholds (they can fail)
    other = lite.reset_to_init(again, init[1])
    base = lite.reset_to_init(std, init[0])
    a, b = base["agentview_image"], other["agentview_image"]
    assert ssim(a, b) < MIN_SSIM and frac_off(a, b) > MAX_OFF64, (ssim(a, b), frac_off(a, b))
    for e in (std, lt, again):
        lite.gl_current(e)
        e.close()
