"""Where a demo file keeps each thing the dataset reads: a key map.

Our own files use robomimic/robosuite names (``agentview_image``, ``robot0_eef_pos``, ...). LIBERO's
files use other names (``agentview_rgb``, ``ee_states`` = pos + axis-angle, ``gripper_states``),
store frames upside down (OpenGL convention) and keep the instruction inside the JSON attribute
``problem_info``. A ``KeyMap`` names all of that, so one reader serves both. In config a key map is
a plain value: ``null`` (robomimic names), a preset name (``robomimic``, ``libero``), or a dict of
field overrides, optionally with ``preset: libero`` as its base.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

ARM_PLACEHOLDER = "{arm}"
MAX_ARMS = 8


@dataclass(frozen=True)
class KeyMap:
    """Names of the arrays and attributes the reader needs. ``{arm}`` in a proprio key is replaced by
    the arm index (0, 1, ...); with ``arms=None`` the number of arms is the count of consecutive arm
    indices for which any per-arm key exists."""

    cameras: tuple[str, ...] = ("agentview_image", "robot0_eye_in_hand_image")  # obs keys, batch view order
    flip_images: bool = False              # rotate frames 180 degrees on read (LIBERO stores them upside down)
    actions: str = "actions"
    arms: int | None = None                # None: detect from the file
    eef_pos: str | None = "robot{arm}_eef_pos"             # (T, 3)
    eef_quat: str | None = "robot{arm}_eef_quat"           # (T, 4) xyzw, robosuite's convention
    eef_axis_angle: str | None = None                      # (T, 3), used when the quat key is absent
    eef_states: str | None = None                          # (T, >=6) pos + axis-angle, used when the others are absent
    gripper_qpos: str = "robot{arm}_gripper_qpos"          # (T, G)
    gripper_fill: int | None = 2           # gripper key absent (a gripperless robot, e.g. TwoArmPegInHole):
                                           # read zeros of this width, keeping the per-arm layout; None: required
    instruction_attr: str = "instruction"                  # attribute of /data holding the instruction
    instruction_field: str | None = None                   # set: that attribute is JSON and this is the field
    require_env_args: bool = True                          # /data attrs must hold env_args (JSON)

    def __post_init__(self):
        if not self.cameras:
            raise ValueError("KeyMap.cameras: need at least one camera obs key")
        if self.arms is not None and not 1 <= self.arms <= MAX_ARMS:
            raise ValueError(f"KeyMap.arms: expected 1..{MAX_ARMS} or None, got {self.arms}")
        if self.gripper_fill is not None and self.gripper_fill < 1:
            raise ValueError(f"KeyMap.gripper_fill: expected a width >= 1 or None, got {self.gripper_fill}")
        if self.eef_pos is None and self.eef_states is None:
            raise ValueError("KeyMap: eef_pos or eef_states must name a key")
        if self.eef_quat is None and self.eef_axis_angle is None and self.eef_states is None:
            raise ValueError("KeyMap: one of eef_quat, eef_axis_angle, eef_states must name a key")

    # -- resolution against one demo's obs keys ------------------------------------------------
    def num_arms(self, obs_keys: Sequence[str]) -> int:
        if self.arms is not None:
            return self.arms
        templates = [k for k in (self.eef_pos, self.eef_quat, self.eef_axis_angle, self.eef_states,
                                 self.gripper_qpos) if k]
        if not any(ARM_PLACEHOLDER in k for k in templates):
            return 1
        keys = set(obs_keys)
        n = 0
        while n < MAX_ARMS and any(_arm_key(k, n) in keys for k in templates):
            n += 1
        return n

    def proprio_parts(self, obs_keys: Sequence[str]) -> list[tuple[str | None, str, slice | None]]:
        """[(obs key, role, column slice)] per proprio part, in batch order. role is 'pos', 'quat',
        'axis_angle' (converted to a quaternion on read), 'gripper' or 'zeros' (an absent gripper,
        key None, slice(0, gripper_fill)). Raises KeyError naming what is missing."""
        keys = set(obs_keys)
        arms = self.num_arms(obs_keys)
        if arms == 0:
            raise KeyError(f"no arm found: none of {self._pos_candidates(0)} present")
        parts: list[tuple[str, str, slice | None]] = []
        for a in range(arms):
            states = _arm_key(self.eef_states, a)
            pos = _arm_key(self.eef_pos, a)
            if pos in keys:
                parts.append((pos, "pos", None))
            elif states in keys:
                parts.append((states, "pos", slice(0, 3)))
            else:
                raise KeyError(f"arm {a}: eef position missing, expected one of {self._pos_candidates(a)}")
            quat, aa = _arm_key(self.eef_quat, a), _arm_key(self.eef_axis_angle, a)
            if quat in keys:
                parts.append((quat, "quat", None))
            elif aa in keys:
                parts.append((aa, "axis_angle", None))
            elif states in keys:
                parts.append((states, "axis_angle", slice(3, 6)))
            else:
                cands = [k for k in (quat, aa, states) if k]
                raise KeyError(f"arm {a}: eef orientation missing, expected one of {cands}")
            grip = _arm_key(self.gripper_qpos, a)
            if grip in keys:
                parts.append((grip, "gripper", None))
            elif self.gripper_fill is not None:
                parts.append((None, "zeros", slice(0, self.gripper_fill)))
            else:
                raise KeyError(f"arm {a}: gripper state missing, expected {grip!r}")
        return parts

    def _pos_candidates(self, a: int) -> list[str]:
        return [k for k in (_arm_key(self.eef_pos, a), _arm_key(self.eef_states, a)) if k]

    def instruction(self, data_attrs: Mapping[str, Any]) -> str:
        """The language instruction from /data's attributes. Raises KeyError / ValueError naming the attr."""
        if self.instruction_attr not in data_attrs:
            raise KeyError(f"attribute {self.instruction_attr!r} (instruction) missing from /data")
        raw = _as_str(data_attrs[self.instruction_attr])
        if self.instruction_field is not None:
            try:
                raw = json.loads(raw)[self.instruction_field]
            except (json.JSONDecodeError, KeyError, TypeError) as e:
                raise ValueError(f"attribute {self.instruction_attr!r}: expected JSON with field "
                                 f"{self.instruction_field!r} ({type(e).__name__}: {e})") from None
            raw = str(raw)
        if not raw.strip():
            raise ValueError(f"attribute {self.instruction_attr!r}: instruction is empty")
        return raw

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["cameras"] = list(self.cameras)
        return d


def _arm_key(template: str | None, arm: int) -> str | None:
    return None if template is None else template.replace(ARM_PLACEHOLDER, str(arm))


def _as_str(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


ROBOMIMIC = KeyMap()
LIBERO = KeyMap(
    cameras=("agentview_rgb", "eye_in_hand_rgb"),
    flip_images=True,
    arms=1,
    eef_pos="ee_pos",
    eef_quat=None,
    eef_axis_angle="ee_ori",
    eef_states="ee_states",
    gripper_qpos="gripper_states",
    gripper_fill=None,
    instruction_attr="problem_info",
    instruction_field="language_instruction",
)
PRESETS: dict[str, KeyMap] = {"robomimic": ROBOMIMIC, "libero": LIBERO}


def make_key_map(spec: KeyMap | str | Mapping[str, Any] | None = None,
                 cameras: Sequence[str] | None = None) -> KeyMap:
    """Build a KeyMap from a config value. ``cameras`` (robosuite camera names, e.g. the data config's
    ``[agentview, robot0_eye_in_hand]``) sets the image keys ``<camera>_image`` of the robomimic map
    when the spec does not name its own."""
    if isinstance(spec, KeyMap):
        return spec
    overrides: dict[str, Any] = {}
    preset = "robomimic"
    if isinstance(spec, str):
        preset = spec
    elif isinstance(spec, Mapping):
        overrides = dict(spec)
        preset = overrides.pop("preset", "robomimic")
    elif spec is not None:
        raise TypeError(f"key_map: expected null, a preset name {sorted(PRESETS)} or a dict, got {type(spec).__name__}")
    if preset not in PRESETS:
        raise ValueError(f"key_map: unknown preset {preset!r}; valid: {sorted(PRESETS)}")
    valid = {f.name for f in dataclasses.fields(KeyMap)}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise ValueError(f"key_map: unknown field(s) {unknown}; valid: {sorted(valid | {'preset'})}")
    if "cameras" in overrides:
        overrides["cameras"] = tuple(overrides["cameras"])
    elif cameras is not None and preset == "robomimic":
        overrides["cameras"] = tuple(f"{c}_image" for c in cameras)
    return dataclasses.replace(PRESETS[preset], **overrides)


def axis_angle_to_quat(aa: np.ndarray) -> np.ndarray:
    """(..., 3) axis-angle -> (..., 4) quaternion xyzw (robosuite's convention, inverse of its
    quat2axisangle). Zero rotation maps to the identity (0, 0, 0, 1)."""
    aa = np.asarray(aa, dtype=np.float64)
    if aa.shape[-1] != 3:
        raise ValueError(f"axis_angle_to_quat: expected (..., 3), got {aa.shape}")
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(x/2)/x -> 1/2 as x -> 0; the series keeps small angles exact without dividing by ~0
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([aa * scale, np.cos(half)], axis=-1)
