"""Scene geometry for the LIBERO experts: bodies of BDDL objects, their collision boxes, support heights.

LIBERO builds objects from many small collision boxes (a bowl is ~40); an object's extent is the
union of its collision geoms' boxes (``geom_aabb`` is each geom's box in its own frame).
"""

from __future__ import annotations

import mujoco
import numpy as np


def root_body(raw_env, name: str) -> int:
    """Body id of a BDDL object or fixture (its root body)."""
    for d in (raw_env.objects_dict, raw_env.fixtures_dict):
        if name in d:
            return raw_env.sim.model.body_name2id(d[name].root_body)
    raise KeyError(f"{name!r} is not an object or fixture of this scene; objects: {sorted(raw_env.objects_dict)}, "
                   f"fixtures: {sorted(raw_env.fixtures_dict)}")


def subtree(model, body: int) -> list[int]:
    """``body`` and all bodies below it."""
    out = [body]
    for b in range(body + 1, model.nbody):   # MuJoCo orders bodies depth-first: descendants follow
        if model.body_parentid[b] in out:
            out.append(b)
    return out


def collision_geoms(model, body: int) -> np.ndarray:
    bodies = set(subtree(model, body))
    return np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies
                     and (model.geom_contype[g] or model.geom_conaffinity[g])], dtype=int)


def geoms_aabb(sim, geoms: np.ndarray, frame: tuple[np.ndarray, np.ndarray] | None = None):
    """(lo, hi) box around ``geoms``, in world axes or in ``frame`` = (origin, rotation) axes."""
    m, d = sim.model, sim.data
    origin, rot = frame if frame is not None else (np.zeros(3), np.eye(3))
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for g in geoms:
        centre, half = m.geom_aabb[g][:3], m.geom_aabb[g][3:]
        r = rot.T @ np.asarray(d.geom_xmat[g]).reshape(3, 3)   # geom axes in the frame
        p = rot.T @ (np.asarray(d.geom_xpos[g]) + np.asarray(d.geom_xmat[g]).reshape(3, 3) @ centre - origin)
        ext = np.abs(r) @ half
        lo, hi = np.minimum(lo, p - ext), np.maximum(hi, p + ext)
    return lo, hi


def body_pose(sim, body: int) -> tuple[np.ndarray, np.ndarray]:
    return np.array(sim.data.body_xpos[body]), np.array(sim.data.body_xmat[body]).reshape(3, 3)


def support_z(sim, xy, z_from: float, exclude_body: int = -1) -> float:
    """Height of the first surface straight below (x, y, z_from) (collision and visual geoms of groups
    0-1, i.e. no robot-site markers), or -inf if there is none."""
    geomid = np.zeros(1, dtype=np.int32)
    groups = np.array([1, 1, 0, 0, 0, 0], dtype=np.uint8)
    dist = mujoco.mj_ray(sim.model._model, sim.data._data, np.array([xy[0], xy[1], z_from], dtype=np.float64),
                         np.array([0.0, 0.0, -1.0]), groups, 1, int(exclude_body), geomid)
    return z_from - dist if dist >= 0 else -np.inf


def top_near(sim, geoms: np.ndarray, xy, radius: float) -> float:
    """Highest top among ``geoms`` whose boxes come within ``radius`` of ``xy`` (a support surface
    under a footprint), or -inf."""
    top = -np.inf
    for g in geoms:
        lo, hi = geoms_aabb(sim, [g])
        gap = np.maximum(np.maximum(lo[:2] - xy, xy - hi[:2]), 0.0)
        if np.linalg.norm(gap) < radius:
            top = max(top, hi[2])
    return top
