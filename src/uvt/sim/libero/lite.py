"""Opt-in "lite" rendering for LIBERO scenes on CPU: decimated visual meshes, identical physics.

On a CPU renderer (llvmpipe, ``MUJOCO_GL=egl`` without a GPU) a LIBERO step is dominated by drawing
~300k mesh triangles per camera: scanned objects and the Panda's CAD meshes are far denser than a
64-128 px image can show. This module builds, once, a *lite* copy of the asset trees in which every
mesh that is used only by visual geoms is decimated (meshoptimizer's simplifier), and can point
LIBERO (and robosuite's robot models) at that copy for the current process. Nothing else changes:

* collision meshes and every XML are untouched, and robosuite compiles with
  ``inertiagrouprange="0 0"``, so visual geoms (group >= 1, contype = conaffinity = 0) carry no mass:
  the physics is bit-identical (``tests/sim/test_libero_lite.py`` steps both and compares qpos);
* the copy is mostly symlinks to the installed trees; only transformed files are real. It lives in the
  project's artifact cache (``uvt.core.cache``), keyed by the settings and the sources, built in a temp dir
  and renamed into place, so a killed build is never taken for a finished one;
* it is off unless asked for: nothing here runs on import, the default asset lookup is untouched.

Use::

    from uvt.sim.libero import lite
    assets = lite.build_lite_assets()          # cached; the first build takes ~15 s
    with lite.lite_assets(assets):             # envs built inside use the lite tree
        env = OffScreenRenderEnv(bddl_file_name=..., hard_reset=False)

``hard_reset=False`` matters: a hard reset re-reads the XMLs, so an env built in lite mode and reset
after ``deactivate()`` would reload the standard meshes. Images differ slightly from the standard
render (docs/libero_render.md has the numbers): a lite result is a different render mode and must be
recorded as such, never reported as the standard LIBERO protocol.

LIBERO's own setup (assets link, offline config, the mount patch) is ``uvt.sim.libero.assets``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import struct
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger(__name__)

STAGE = "libero_lite"
LITE_VERSION = "1"  # part of the cache key: bump whenever the transform's output changes
MESH_EXTS = (".msh", ".obj", ".stl")
IMAGE_EXTS = (".png", ".jpg", ".jpeg")

# XMLs of robosuite's tree that LIBERO scenes load (Panda, its gripper, the mounts). Only their
# visual meshes are decimated; the rest of robosuite's tree is linked unchanged.
ROBOSUITE_SCOPE = ("robots/panda/robot.xml", "grippers/panda_gripper.xml",
                   "bases/rethink_mount.xml", "bases/rethink_minimal_mount.xml")


@dataclass(frozen=True)
class LiteSettings:
    """What the lite transform does. Every field is part of the cache key.

    face_ratio: keep about this fraction of a visual mesh's triangles.
    min_faces: meshes with at most this many triangles are kept as they are, and no mesh is
        decimated below it (small meshes cost little and lose shape fast).
    max_error: meshoptimizer's error bound, relative to the mesh's extent; decimation stops at
        whichever of face_ratio / max_error comes first.
    texture_max: if set, textures whose longer side exceeds it are downscaled by a power of two
        until it fits (LIBERO ships 4096 px object textures for 64-128 px images).
    robot: also decimate the Panda/gripper/mount visual meshes from robosuite's tree (about half
        of a LIBERO scene's triangles).
    """

    face_ratio: float = 0.1
    min_faces: int = 500
    max_error: float = 0.01
    texture_max: int | None = None
    robot: bool = True

    def __post_init__(self):
        if not 0.0 < self.face_ratio <= 1.0:
            raise ValueError(f"face_ratio must be in (0, 1], got {self.face_ratio!r}")
        if isinstance(self.min_faces, bool) or not isinstance(self.min_faces, int) or self.min_faces < 4:
            raise ValueError(f"min_faces must be an int >= 4, got {self.min_faces!r}")
        if not self.max_error > 0.0:
            raise ValueError(f"max_error must be > 0, got {self.max_error!r}")
        if self.texture_max is not None and (isinstance(self.texture_max, bool)
                                             or not isinstance(self.texture_max, int) or self.texture_max < 8):
            raise ValueError(f"texture_max must be None or an int >= 8, got {self.texture_max!r}")

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class LiteAssets:
    """A finished lite tree. ``libero_root / "assets"`` mirrors LIBERO's asset tree;
    ``robosuite_root`` mirrors ``robosuite/models/assets`` (None unless ``settings.robot``)."""

    path: Path
    settings: LiteSettings
    libero_root: Path
    robosuite_root: Path | None

    @property
    def meta(self) -> dict:
        return json.loads((self.path / "meta.json").read_text())


# ------------------------------------------------------------------------------------------------
# Sources and the minimal LIBERO setup
# ------------------------------------------------------------------------------------------------
def _looks_like_libero_tree(p: Path) -> bool:
    return (p / "scenes").is_dir() and (p / "stable_scanned_objects").is_dir()


def libero_asset_root() -> Path:
    """The installed LIBERO asset tree (the directory holding ``scenes/``), resolved, after the one
    offline setup (``uvt.sim.libero.assets.ensure_libero``: never downloads)."""
    from uvt.sim.libero.assets import ensure_libero

    return ensure_libero().asset_tree


_RS_ORIG_ROOT: str | None = None


def robosuite_asset_root() -> Path:
    """robosuite's own ``models/assets`` (the original, even while a lite tree is active)."""
    import robosuite.models

    return Path(_RS_ORIG_ROOT or robosuite.models.assets_root).resolve()


_LIBERO_PATH_MODULES = ("google_scanned_objects", "hope_objects", "turbosquid_objects",
                        "articulated_objects", "site_object", "target_zones")


def _libero_modules(package: str = "libero.libero"):
    """LIBERO's modules that resolve asset paths from module globals at construction time: the object
    classes (``absolute_path / "assets/..."``) and the BDDL base env (``DIR_PATH/../assets/<scene>``).
    ``package="liberopro.liberopro"``: LIBERO-PRO's copies of them."""
    import importlib

    from uvt.sim.libero.assets import ensure_libero

    ensure_libero()   # before LIBERO's first import: it picks its config file then
    mods = [importlib.import_module(f"{package}.envs.objects.{m}") for m in _LIBERO_PATH_MODULES]
    return mods, importlib.import_module(f"{package}.envs.bddl_base_domain")


def _path_modules() -> list:
    """``_libero_modules()`` of LIBERO, and of LIBERO-PRO once it is set up (``uvt.sim.libero.pro``)."""
    import sys

    packages = ["libero.libero"] + (["liberopro.liberopro"] if "liberopro.liberopro.envs" in sys.modules else [])
    return [_libero_modules(p) for p in packages]


def _libero_paths() -> dict:
    """The asset-path globals in force now: {(module, attribute): value}."""
    out = {}
    for mods, bbd in _path_modules():
        out.update({(m, "absolute_path"): m.absolute_path for m in mods})
        out[(bbd, "DIR_PATH")] = bbd.DIR_PATH
    return out


def _set_libero_root(root: Path) -> None:
    """Make LIBERO (and LIBERO-PRO) read ``root / "assets"`` for envs built from now on, in this process only."""
    import pathlib

    for mods, bbd in _path_modules():
        for m in mods:
            m.absolute_path = pathlib.Path(root)
        # bddl_base_domain joins DIR_PATH + "../assets" and normalizes it lexically (os.path.abspath).
        bbd.DIR_PATH = str(Path(root) / "envs")


# ------------------------------------------------------------------------------------------------
# Mesh files: MuJoCo's .msh, Wavefront .obj, binary .stl
# ------------------------------------------------------------------------------------------------
@dataclass
class Mesh:
    """Triangles over welded vertices: ``pos`` (V, 3) float32, optional ``uv`` (V, 2), ``faces`` (F, 3)."""

    pos: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None
    normals: np.ndarray | None = None


def read_msh(path: Path) -> Mesh:
    """MuJoCo's legacy binary mesh: int32 counts (nvertex, nnormal, ntexcoord, nface), then float32
    vertices, normals, texcoords and int32 faces."""
    b = Path(path).read_bytes()
    if len(b) < 16:
        raise ValueError(f"{path}: too short for a .msh header")
    nv, nn, nt, nf = struct.unpack("<4i", b[:16])
    if min(nv, nn, nt, nf) < 0 or nn not in (0, nv) or nt not in (0, nv) \
            or len(b) != 16 + 4 * (3 * nv + 3 * nn + 2 * nt + 3 * nf):
        raise ValueError(f"{path}: not a valid .msh file (counts {nv, nn, nt, nf}, {len(b)} bytes)")
    o = 16
    pos = np.frombuffer(b, np.float32, 3 * nv, o).reshape(nv, 3)
    o += 12 * nv
    nrm = np.frombuffer(b, np.float32, 3 * nn, o).reshape(nn, 3) if nn else None
    o += 12 * nn
    uv = np.frombuffer(b, np.float32, 2 * nt, o).reshape(nt, 2) if nt else None
    o += 8 * nt
    faces = np.frombuffer(b, np.int32, 3 * nf, o).reshape(nf, 3)
    if nf and (faces.min() < 0 or faces.max() >= nv):
        raise ValueError(f"{path}: face index out of range")
    return Mesh(pos.copy(), faces.astype(np.int64), None if uv is None else uv.copy(),
                None if nrm is None else nrm.copy())


def write_msh(path: Path, m: Mesh) -> None:
    nv, nf = len(m.pos), len(m.faces)
    nn = 0 if m.normals is None else nv
    nt = 0 if m.uv is None else nv
    with open(path, "wb") as f:
        f.write(struct.pack("<4i", nv, nn, nt, nf))
        f.write(np.ascontiguousarray(m.pos, np.float32).tobytes())
        if nn:
            f.write(np.ascontiguousarray(m.normals, np.float32).tobytes())
        if nt:
            f.write(np.ascontiguousarray(m.uv, np.float32).tobytes())
        f.write(np.ascontiguousarray(m.faces, np.int32).tobytes())


def read_obj(path: Path) -> Mesh:
    """Positions, texture coordinates and faces of a Wavefront OBJ (polygons fan-triangulated, all
    groups merged, as MuJoCo does). Normals are dropped; MuJoCo recomputes them."""
    vs: list[list[float]] = []
    vts: list[list[float]] = []
    corners: list[tuple[int, int]] = []  # (v index, vt index or -1), 3 per triangle
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if line.startswith("v "):
                vs.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                p = line.split()[1:3]
                vts.append([float(p[0]), float(p[1]) if len(p) > 1 else 0.0])
            elif line.startswith("f "):
                poly = []
                for tok in line.split()[1:]:
                    parts = tok.split("/")
                    vi = int(parts[0])
                    vi = vi - 1 if vi > 0 else len(vs) + vi
                    ti = -1
                    if len(parts) > 1 and parts[1]:
                        ti = int(parts[1])
                        ti = ti - 1 if ti > 0 else len(vts) + ti
                    poly.append((vi, ti))
                for k in range(1, len(poly) - 1):
                    corners += [poly[0], poly[k], poly[k + 1]]
    if not corners:
        raise ValueError(f"{path}: no faces")
    c = np.asarray(corners, np.int64)
    pos = np.asarray(vs, np.float32)[c[:, 0]]
    uv = None
    if vts and (c[:, 1] >= 0).all():
        uv = np.asarray(vts, np.float32)[c[:, 1]]
    return _weld(pos, uv, np.arange(len(c)).reshape(-1, 3))


def write_obj(path: Path, m: Mesh) -> None:
    with open(path, "w") as f:
        f.write("# decimated by uvt.sim.libero.lite\n")
        np.savetxt(f, m.pos, fmt="v %.8g %.8g %.8g")
        if m.uv is not None:
            np.savetxt(f, m.uv, fmt="vt %.8g %.8g")
            fi = m.faces + 1
            np.savetxt(f, np.repeat(fi, 2, axis=1), fmt="f %d/%d %d/%d %d/%d")
        else:
            np.savetxt(f, m.faces + 1, fmt="f %d %d %d")


def read_stl(path: Path) -> Mesh:
    b = Path(path).read_bytes()
    if len(b) >= 84:
        (n,) = struct.unpack("<I", b[80:84])
        if len(b) == 84 + 50 * n:
            rec = np.frombuffer(b, np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]), n, 84)
            return _weld(rec["v"].reshape(-1, 3).copy(), None, np.arange(3 * n).reshape(-1, 3))
    raise ValueError(f"{path}: not a binary STL (MuJoCo reads binary STL only)")


def write_stl(path: Path, m: Mesh) -> None:
    tri = m.pos[m.faces].astype(np.float32)  # (F, 3, 3)
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    rec = np.zeros(len(tri), np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]))
    rec["n"], rec["v"] = nrm, tri
    with open(path, "wb") as f:
        f.write(b"uvt lite".ljust(80, b"\0"))
        f.write(struct.pack("<I", len(rec)))
        f.write(rec.tobytes())


READERS = {".msh": read_msh, ".obj": read_obj, ".stl": read_stl}
WRITERS = {".msh": write_msh, ".obj": write_obj, ".stl": write_stl}


def _weld(pos: np.ndarray, uv: np.ndarray | None, faces: np.ndarray) -> Mesh:
    """Merge vertices with identical position (and uv). LIBERO's and robosuite's meshes are triangle
    soups (3 vertices per face); a simplifier needs shared vertices to collapse edges. Vertices with
    equal position but different uv stay apart: meshoptimizer sees them as a seam and keeps it."""
    key = pos if uv is None else np.hstack([pos, uv])
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    faces = inv.reshape(-1)[faces]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])]
    return Mesh(np.ascontiguousarray(uniq[:, :3], np.float32), faces.astype(np.int64),
                None if uv is None else np.ascontiguousarray(uniq[:, 3:5], np.float32))


def load_mesh(path: Path, keep_uv: bool) -> Mesh:
    """A mesh file as welded triangles. Normals are dropped (MuJoCo recomputes them for the decimated
    surface, keeping sharp creases); uvs are dropped unless ``keep_uv`` (a textured material uses it)."""
    ext = Path(path).suffix.lower()
    m = READERS[ext](path)
    if ext == ".msh":
        m = _weld(m.pos[m.faces.reshape(-1)], None if (m.uv is None or not keep_uv) else m.uv[m.faces.reshape(-1)],
                  np.arange(3 * len(m.faces)).reshape(-1, 3))
    elif not keep_uv:
        m = _weld(m.pos[m.faces.reshape(-1)], None, np.arange(3 * len(m.faces)).reshape(-1, 3))
    return m


def decimate(m: Mesh, settings: LiteSettings) -> Mesh:
    """meshoptimizer's edge-collapse simplifier on positions. It keeps a subset of the original
    vertices (so uvs stay exact and no vertex moves off the surface), does not collapse across uv
    seams or open borders, and stops at ``face_ratio`` or ``max_error``, whichever comes first."""
    import meshoptimizer

    nf = len(m.faces)
    target = max(settings.min_faces, int(round(nf * settings.face_ratio)))
    if nf <= target:
        return m
    idx = np.ascontiguousarray(m.faces.reshape(-1), np.uint32)
    dst = np.zeros_like(idx)
    n = meshoptimizer.simplify(dst, idx, np.ascontiguousarray(m.pos, np.float32),
                               target_index_count=3 * target, target_error=float(settings.max_error))
    faces = dst[:n].astype(np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return m
    used, inv = np.unique(faces.reshape(-1), return_inverse=True)  # drop vertices no face uses
    return Mesh(m.pos[used], inv.reshape(-1, 3), None if m.uv is None else m.uv[used])


# ------------------------------------------------------------------------------------------------
# Which mesh files are visual-only
# ------------------------------------------------------------------------------------------------
@dataclass
class Scan:
    """Mesh files referenced by the XMLs of a tree, split by use. ``visual``: file -> whether some use
    is textured (uvs matter). A file in ``other`` (collision use, an unparsable XML's reference, a
    mesh referenced from a default) is never modified."""

    visual: dict[Path, bool] = dataclasses.field(default_factory=dict)
    other: set[Path] = dataclasses.field(default_factory=set)
    xml_errors: list[str] = dataclasses.field(default_factory=list)
    names: dict[Path, set[str]] = dataclasses.field(default_factory=dict)  # file -> mesh names it has
    unresolved: set[str] = dataclasses.field(default_factory=set)  # names geoms use but their XML lacks

    def decimatable(self) -> dict[Path, bool]:
        # A name used by a geom in another file (an <include>, a merge) could be a collision use we
        # cannot see: such meshes are left alone.
        return {p: t for p, t in self.visual.items() if p not in self.other and p.suffix.lower() in MESH_EXTS
                and not (self.names.get(p, set()) & self.unresolved)}


_GEOM_DEFAULTS = {"contype": "1", "conaffinity": "1", "group": "0"}


def _class_table(root: ET.Element) -> dict[str, dict[str, str]]:
    """MJCF default classes -> resolved geom attributes (nested classes inherit from their parent)."""
    table: dict[str, dict[str, str]] = {}

    def walk(d: ET.Element, inherited: dict[str, str], name: str):
        attrs = dict(inherited)
        g = d.find("geom")
        if g is not None:
            attrs.update(g.attrib)
        table[name] = attrs
        for child in d.findall("default"):
            walk(child, attrs, child.get("class", name))

    for top in root.findall("default"):
        walk(top, {}, top.get("class", "main"))
    return table


def scan_xml(xml: Path, scan: Scan) -> None:
    """Classify the mesh files one MJCF file references. Paths resolve against the XML's folder, as
    robosuite's ``resolve_asset_dependency`` does."""
    folder = xml.parent
    try:
        root = ET.parse(xml).getroot()
    except ET.ParseError as e:
        scan.xml_errors.append(f"{xml}: {e}")
        import re

        for ref in re.findall(r'file\s*=\s*"([^"]+)"', xml.read_text(errors="replace")):
            scan.other.add((folder / ref).resolve())
        return
    meshes: dict[str, Path] = {}
    for m in root.iter("mesh"):
        if m.get("file"):
            p = (folder / m.get("file")).resolve()
            name = m.get("name") or Path(m.get("file")).stem
            meshes[name] = p
            scan.names.setdefault(p, set()).add(name)
    textured = {mat.get("name"): bool(mat.get("texture")) for mat in root.iter("material")}
    classes = _class_table(root)
    for d in root.iter("default"):
        for g in d.iter("geom"):
            if g.get("mesh") in meshes:
                scan.other.add(meshes[g.get("mesh")])

    def walk(el: ET.Element, childclass: str):
        for child in el:
            if child.tag == "default":
                continue
            cc = child.get("childclass", childclass)
            if child.tag == "geom" and child.get("mesh"):
                attrs = {**_GEOM_DEFAULTS, **classes.get("main", {}),
                         **classes.get(child.get("class", childclass), {}), **child.attrib}
                path = meshes.get(attrs["mesh"])
                if path is None:
                    scan.unresolved.add(attrs["mesh"])
                    continue
                visual = attrs["contype"] == "0" and attrs["conaffinity"] == "0" and int(attrs["group"]) >= 1
                if visual:
                    scan.visual[path] = scan.visual.get(path, False) or textured.get(attrs.get("material"), False)
                else:
                    scan.other.add(path)
            walk(child, cc)

    walk(root, "main")


def scan_tree(root: Path, xmls: Iterable[Path] | None = None) -> Scan:
    scan = Scan()
    for xml in sorted(xmls if xmls is not None else Path(root).rglob("*.xml")):
        scan_xml(Path(xml), scan)
    return scan


# ------------------------------------------------------------------------------------------------
# Building the lite tree
# ------------------------------------------------------------------------------------------------
def _cache_root() -> Path:
    from uvt.core.cache import ArtifactCache

    return ArtifactCache().root


def _tree_fingerprint(root: Path, files: Iterable[Path]) -> str:
    """Identity of the transformed inputs (path, size, mtime), so a changed source tree gets a new key."""
    h = hashlib.sha256(str(root).encode())
    for f in sorted(files):
        st = f.stat()
        h.update(f"{f.relative_to(root)}|{st.st_size}|{st.st_mtime_ns}".encode())
    return h.hexdigest()[:16]


def _downscale_factor(h: int, w: int, limit: int) -> int:
    f = 1
    while max(h, w) // f > limit and h % (2 * f) == 0 and w % (2 * f) == 0:
        f *= 2
    return f


def _transform_image(src: Path, dst: Path, limit: int) -> bool:
    """Write a downscaled copy (INTER_AREA, power-of-two factor so cube/grid layouts stay exact).
    Returns False (nothing written) when the image already fits or cannot be read."""
    import cv2

    img = cv2.imread(str(src), cv2.IMREAD_UNCHANGED)
    if img is None:
        return False
    f = _downscale_factor(img.shape[0], img.shape[1], limit)
    if f == 1:
        return False
    small = cv2.resize(img, (img.shape[1] // f, img.shape[0] // f), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(src.suffix.lower(), small)
    if not ok:
        return False
    dst.write_bytes(buf.tobytes())
    return True


def _mujoco_loads(path: Path) -> bool:
    """Whether MuJoCo compiles a model holding this mesh file (a decimated mesh can become degenerate)."""
    import mujoco

    xml = (f'<mujoco><asset><mesh name="m" file="{path}"/></asset><worldbody>'
           '<geom type="mesh" mesh="m" contype="0" conaffinity="0" group="1"/></worldbody></mujoco>')
    try:
        mujoco.MjModel.from_xml_string(xml)
        return True
    except ValueError:  # MuJoCo's compile errors
        return False


def _mirror(src_root: Path, dst_root: Path, real: Mapping[Path, Path]) -> None:
    """Make ``dst_root`` mirror ``src_root``: links to the originals, except the files in ``real``
    (source path -> already written transformed file), which are moved in. Directories with no
    transformed file below them become one directory link."""
    need: set[Path] = set()
    for p in real:
        need.update(p.relative_to(src_root).parents)

    def walk(rel: Path):
        (dst_root / rel).mkdir(parents=True, exist_ok=True)
        for entry in sorted(os.scandir(src_root / rel), key=lambda e: e.name):
            r = rel / entry.name
            src = (src_root / r).resolve()
            if r in need and entry.is_dir():
                walk(r)
            elif src in real:
                os.replace(real[src], dst_root / r)
            else:
                os.symlink(src, dst_root / r, target_is_directory=entry.is_dir())

    walk(Path("."))


def _transform_tree(src_root: Path, dst_root: Path, scan: Scan, settings: LiteSettings, images: bool,
                    stats: dict) -> None:
    staging = dst_root.parent / f".staging-{dst_root.name}"
    staging.mkdir()
    real: dict[Path, Path] = {}
    for i, (path, textured) in enumerate(sorted(scan.decimatable().items())):
        if not path.is_file():
            continue
        try:
            mesh = load_mesh(path, keep_uv=textured)
        except (ValueError, IndexError) as e:
            stats["skipped"].append(f"{path}: {e}")
            continue
        stats["faces_in"] += int(len(mesh.faces))
        small = decimate(mesh, settings)
        if len(small.faces) >= len(mesh.faces):
            stats["faces_out"] += int(len(mesh.faces))
            continue  # nothing gained: keep the original file (a link)
        out = staging / f"{i}{path.suffix.lower()}"
        WRITERS[path.suffix.lower()](out, small)
        if not _mujoco_loads(out):
            stats["skipped"].append(f"{path}: decimated mesh does not compile; kept the original")
            stats["faces_out"] += int(len(mesh.faces))
            out.unlink()
            continue
        stats["faces_out"] += int(len(small.faces))
        stats["meshes"] += 1
        real[path] = out
    if images and settings.texture_max is not None:
        for j, img in enumerate(sorted(p for p in src_root.rglob("*") if p.suffix.lower() in IMAGE_EXTS)):
            out = staging / f"img{j}{img.suffix.lower()}"
            if _transform_image(img.resolve(), out, settings.texture_max):
                real[img.resolve()] = out
                stats["textures"] += 1
    _mirror(src_root, dst_root, real)
    staging.rmdir()


def lite_key(settings: LiteSettings, libero_tree: Path, robosuite_tree: Path | None) -> str:
    """Cache key: settings, transform version, meshoptimizer version and the source trees' identity."""
    from importlib.metadata import PackageNotFoundError, version

    from uvt.core.config import stage_key

    try:
        mo_version = version("meshoptimizer")
    except PackageNotFoundError:
        raise ImportError("LIBERO lite mode needs meshoptimizer: pip install 'meshoptimizer==0.2.30a0'") from None

    def fp(root: Path, xmls=None):
        scan = scan_tree(root, xmls)
        return _tree_fingerprint(root, [p for p in scan.decimatable() if p.is_file()])

    cfg = {"settings": settings.as_dict(), "meshoptimizer": mo_version,
           "libero": {"root": str(libero_tree), "fp": fp(libero_tree)}}
    if settings.texture_max is not None:
        cfg["libero"]["images"] = _tree_fingerprint(
            libero_tree, [p for p in libero_tree.rglob("*") if p.suffix.lower() in IMAGE_EXTS and p.is_file()])
    if settings.robot and robosuite_tree is not None:
        cfg["robosuite"] = {"root": str(robosuite_tree), "scope": list(ROBOSUITE_SCOPE),
                            "fp": fp(robosuite_tree, _scope(robosuite_tree))}
    return stage_key(STAGE, cfg, version=LITE_VERSION)


def _scope(robosuite_tree: Path) -> list[Path]:
    xmls = [robosuite_tree / s for s in ROBOSUITE_SCOPE]
    missing = [str(x) for x in xmls if not x.is_file()]
    if missing:
        raise FileNotFoundError(f"robosuite XMLs expected by the lite transform are missing: {missing}")
    return xmls


def find_lite_assets(settings: LiteSettings = LiteSettings(), *, cache_root: str | os.PathLike | None = None,
                     libero_tree: str | os.PathLike | None = None,
                     robosuite_tree: str | os.PathLike | None = None) -> LiteAssets | None:
    """The finished lite tree for these settings, or None (never builds; a partial build is None)."""
    from uvt.core.cache import ArtifactCache

    lt, rt = _sources(libero_tree, robosuite_tree, settings)
    art = ArtifactCache(cache_root).get(STAGE, lite_key(settings, lt, rt))
    return None if art is None else _as_lite(art.path, settings)


def _sources(libero_tree, robosuite_tree, settings) -> tuple[Path, Path | None]:
    lt = Path(libero_tree).resolve() if libero_tree is not None else libero_asset_root()
    if not _looks_like_libero_tree(lt):
        raise FileNotFoundError(f"{lt} is not a LIBERO asset tree (no scenes/ and stable_scanned_objects/)")
    rt = None
    if settings.robot:
        rt = Path(robosuite_tree).resolve() if robosuite_tree is not None else robosuite_asset_root()
    return lt, rt


def _as_lite(path: Path, settings: LiteSettings) -> LiteAssets:
    rs = path / "robosuite_tree"
    return LiteAssets(path, settings, path / "libero_tree", rs if rs.is_dir() else None)


def build_lite_assets(settings: LiteSettings = LiteSettings(), *, cache_root: str | os.PathLike | None = None,
                      libero_tree: str | os.PathLike | None = None, robosuite_tree: str | os.PathLike | None = None,
                      force: bool = False) -> LiteAssets:
    """Build (or reuse) the lite asset tree for ``settings``; returns it.

    One-time and cached under ``<cache>/libero_lite/<key>`` (``cache_root``, else ``$UVT_CACHE``, else
    ``.cache/uvt``). The build runs in a temp dir that is renamed into place only when complete and
    holds an inter-process lock, so parallel jobs build once and a killed build is never reused.
    The source trees are only read. ``meta.json`` records the settings and face counts."""
    from uvt.core.cache import ArtifactCache, cached_stage

    lt, rt = _sources(libero_tree, robosuite_tree, settings)
    key = lite_key(settings, lt, rt)

    def build(work: Path):
        stats: dict[str, Any] = {"faces_in": 0, "faces_out": 0, "meshes": 0, "textures": 0, "skipped": []}
        lib_scan = scan_tree(lt)
        (work / "libero_tree").mkdir()
        _transform_tree(lt, work / "libero_tree" / "assets", lib_scan, settings, images=True, stats=stats)
        if rt is not None:
            rs_scan = scan_tree(rt, _scope(rt))
            _transform_tree(rt, work / "robosuite_tree", rs_scan, settings, images=False, stats=stats)
        stats["xml_errors"] = lib_scan.xml_errors
        (work / "stats.json").write_text(json.dumps(stats, indent=2))
        log.info("lite assets: %d meshes decimated, %d -> %d faces, %d textures downscaled",
                 stats["meshes"], stats["faces_in"], stats["faces_out"], stats["textures"])

    cache = ArtifactCache(cache_root)
    cache.clean_partial()
    meta = {"settings": settings.as_dict(), "libero_tree": str(lt), "robosuite_tree": str(rt) if rt else None,
            "lite_version": LITE_VERSION}
    art, _ = cached_stage(cache, STAGE, key, build, meta=meta, force=force)
    return _as_lite(art.path, settings)


# ------------------------------------------------------------------------------------------------
# Pointing the current process at a lite tree, and back
# ------------------------------------------------------------------------------------------------
_ACTIVE: LiteAssets | None = None
_SAVED: tuple[dict, str] | None = None   # the asset-path globals and robosuite root to restore


def active() -> LiteAssets | None:
    """The lite tree envs built now would use, or None (standard assets)."""
    return _ACTIVE


def activate(assets: LiteAssets) -> None:
    """Envs built from now on in this process (LIBERO scenes, and robosuite robots if
    ``settings.robot``) read the lite tree. Undo with ``deactivate``."""
    global _ACTIVE, _SAVED, _RS_ORIG_ROOT
    if not (assets.path / "meta.json").is_file() or not (assets.libero_root / "assets").is_dir():
        raise FileNotFoundError(f"{assets.path} is not a finished lite tree (no meta.json or libero_tree/assets)")
    import robosuite.models

    if _ACTIVE is None:
        _SAVED = (_libero_paths(), robosuite.models.assets_root)
        _RS_ORIG_ROOT = robosuite.models.assets_root
    _set_libero_root(assets.libero_root)
    # robosuite reads models.assets_root at call time (mjcf_utils.xml_path_completion).
    robosuite.models.assets_root = str(assets.robosuite_root) if assets.robosuite_root else _RS_ORIG_ROOT
    _ACTIVE = assets


def deactivate() -> None:
    """Back to the asset lookup that was in force before ``activate`` (no-op if not active)."""
    global _ACTIVE, _SAVED
    if _ACTIVE is None:
        return
    import robosuite.models

    paths, rs_root = _SAVED
    for (module, attr), value in paths.items():
        setattr(module, attr, value)
    robosuite.models.assets_root = rs_root
    _ACTIVE, _SAVED = None, None


@contextlib.contextmanager
def lite_assets(assets: LiteAssets | LiteSettings | None = None, **build_kw) -> Iterator[LiteAssets]:
    """``with lite_assets():`` build (cached) and activate a lite tree; deactivate on exit."""
    if not isinstance(assets, LiteAssets):
        assets = build_lite_assets(assets or LiteSettings(), **build_kw)
    activate(assets)
    try:
        yield assets
    finally:
        deactivate()


# ------------------------------------------------------------------------------------------------
# Measuring
# ------------------------------------------------------------------------------------------------
def rendered_mesh_faces(sim) -> int:
    """Mesh triangles one camera pass draws: mesh geoms in the geom groups the offscreen context shows
    (robosuite hides group 0, the collision geoms), counted per geom."""
    import mujoco

    m = sim.model._model
    ctx = getattr(sim, "_render_context_offscreen", None)
    groups = np.asarray(ctx.vopt.geomgroup) if ctx is not None else np.array([0, 1, 1, 0, 0, 0])
    is_mesh = m.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    shown = groups[np.clip(m.geom_group, 0, 5)] != 0
    sel = is_mesh & shown & (m.geom_rgba[:, 3] > 0)
    return int(m.mesh_facenum[m.geom_dataid[sel]].sum())


# ------------------------------------------------------------------------------------------------
# A minimal LIBERO scene builder (benchmark and tests; the project's env builder supersedes it)
# ------------------------------------------------------------------------------------------------
def libero_env(suite: str, task_id: int = 0, *, image_size: int = 64,
               cameras: tuple[str, ...] = ("agentview", "robot0_eye_in_hand"), render: bool = True,
               fast_render: bool = True, seed: int | None = 0):
    """A LIBERO ``OffScreenRenderEnv`` for one benchmark task, with the assets lookup in force now
    (standard, or a lite tree after ``activate``). Returns ``(env, init_states)``; call
    ``env.reset(); env.set_init_state(init_states[i])``. ``fast_render`` applies
    ``uvt.sim.env.apply_fast_render`` (the project default); False keeps robosuite's render settings.

    ``seed`` seeds numpy's global generator before construction and reset: LIBERO's region samplers
    draw from it, and fixtures (cabinet, stove, ...) are placed once, when the model is built, so two
    envs of one task differ by a few mm unless seeded alike; ``set_init_state`` only sets joints."""
    from uvt.sim.env import _robosuite, apply_fast_render
    from uvt.sim.libero.assets import ensure_libero

    _robosuite()  # upright (opencv) images, quiet robosuite
    ensure_libero()  # assets linked, config offline, the floor-scene mount patched
    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs.env_wrapper import ControlEnv, OffScreenRenderEnv

    bench = benchmark.get_benchmark_dict()
    if suite not in bench:
        raise ValueError(f"unknown LIBERO suite {suite!r}; known: {sorted(bench)}")
    s = bench[suite]()
    task = s.get_task(task_id)
    bddl = os.path.join(get_libero_path("bddl_files"), task.problem_folder, task.bddl_file)
    if seed is not None:
        np.random.seed(seed)
    if render:
        env = OffScreenRenderEnv(bddl_file_name=bddl, camera_heights=int(image_size), camera_widths=int(image_size),
                                 camera_names=list(cameras), hard_reset=False)
    else:  # OffScreenRenderEnv always makes a renderer; the base wrapper can go without
        env = ControlEnv(bddl_file_name=bddl, camera_names=[], has_offscreen_renderer=False, use_camera_obs=False,
                         hard_reset=False)
    if seed is not None:
        np.random.seed(seed)
    env.reset()
    if render and fast_render:
        apply_fast_render(env.env)
    return env, s.get_task_init_states(task_id)


def reset_to_init(env, init_state: np.ndarray, seed: int | None = 0) -> dict:
    """``env.reset()`` then ``set_init_state``, with numpy's global generator seeded first: LIBERO
    re-places fixtures (``model.body_pos``) on every reset from that generator, and an init state
    holds joints only, so unseeded resets of the same init state differ. Returns the observation.
    Makes the env's GL context current first (robosuite does not; see ``gl_current``)."""
    gl_current(env)
    if seed is not None:
        np.random.seed(seed)
    env.reset()
    return env.set_init_state(init_state)


def gl_current(env) -> None:
    """Make ``env``'s offscreen GL context current. robosuite renders into whatever context is current,
    so with several envs in one process an env otherwise draws with another env's uploaded meshes."""
    ctx = getattr(env.env.sim, "_render_context_offscreen", None)
    if ctx is not None:
        ctx.gl_ctx.make_current()
