"""openpi's websocket policy protocol, as uvt speaks it (no torch here: clients import this too).

Wire format (openpi's ``openpi_client.msgpack_numpy``): every binary frame is one msgpack value; a
numpy array travels as the map ``{b"__ndarray__": True, b"data": raw bytes, b"dtype": dtype.str,
b"shape": [...]}``, a numpy scalar as ``{b"__npgeneric__": True, b"data": item, b"dtype": str}``.
No pickle anywhere: decoding only ever builds plain msgpack values and numeric/string arrays.

A session: the server sends the metadata (one binary frame) on connect, then answers every
observation frame with ``{"actions": (chunk, d) float32, "server_timing": {...}}`` (or (B, chunk, d)
for a batched request, a uvt extension). Errors come back as one *text* frame, which openpi's client
raises as ``RuntimeError``; it starts with one of the words in ``ERROR_KINDS`` and a colon.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 1
RESET_KEY = "uvt/reset"            # request {RESET_KEY: True} -> reply {"reset": True} (uvt extension)
# uvt extension: pins a sampling (flow) policy's noise. In an observation request: that request's noise is drawn
# from a generator seeded with it; in a reset request: the connection's noise stream restarts from it.
SEED_KEY = "uvt/seed"
SEED_LIMIT = 2 ** 63
# Text-frame error prefixes. bad_request and busy leave the connection open; server_error closes it.
BAD_REQUEST, BUSY, SERVER_ERROR = "bad_request", "busy", "server_error"
ERROR_KINDS = (BAD_REQUEST, BUSY, SERVER_ERROR)
# numpy kinds a frame may carry: bool, ints, floats, strings. Object/void/complex never.
ALLOWED_KINDS = "biufUS"
DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
DEFAULT_KEYS = {"images": ["observation/image", "observation/wrist_image"], "state": "observation/state",
                "prompt": "prompt"}   # openpi's LIBERO example (examples/libero/main.py)


class RequestError(ValueError):
    """A request the server will not run; the message goes back to the client as ``bad_request: ...``."""


# -- msgpack + numpy ------------------------------------------------------------------------------
def _encode(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind not in ALLOWED_KINDS:
            raise TypeError(f"cannot send a numpy array of dtype {obj.dtype} (allowed kinds: {ALLOWED_KINDS})")
        return {b"__ndarray__": True, b"data": np.ascontiguousarray(obj).tobytes(), b"dtype": obj.dtype.str,
                b"shape": list(obj.shape)}
    if isinstance(obj, np.generic):
        if obj.dtype.kind not in ALLOWED_KINDS:
            raise TypeError(f"cannot send a numpy scalar of dtype {obj.dtype}")
        return {b"__npgeneric__": True, b"data": obj.item(), b"dtype": obj.dtype.str}
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot send a {type(obj).__name__} (msgpack types and numpy arrays only)")


def _dtype(s: Any) -> np.dtype:
    if not isinstance(s, str | bytes):
        raise RequestError(f"array dtype must be a string, got {type(s).__name__}")
    try:
        dt = np.dtype(s.decode() if isinstance(s, bytes) else s)
    except TypeError as e:
        raise RequestError(f"unknown array dtype {s!r}") from e
    if dt.kind not in ALLOWED_KINDS:
        raise RequestError(f"array dtype {dt} is not allowed (kinds {ALLOWED_KINDS}: bool, int, float, str)")
    return dt


def _decode(obj: dict) -> Any:
    if b"__ndarray__" in obj:
        dt, data, shape = _dtype(obj.get(b"dtype")), obj.get(b"data"), obj.get(b"shape")
        if not isinstance(data, bytes) or not isinstance(shape, list | tuple) or \
                not all(isinstance(n, int) and n >= 0 for n in shape):
            raise RequestError("malformed array: needs bytes 'data' and a list of non-negative int 'shape'")
        n = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        if n != len(data):
            raise RequestError(f"malformed array: shape {list(shape)} of {dt} needs {n} bytes, got {len(data)}")
        return np.frombuffer(data, dtype=dt).reshape(shape)
    if b"__npgeneric__" in obj:
        return _dtype(obj.get(b"dtype")).type(obj.get(b"data"))
    return obj


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, default=_encode, use_bin_type=True)


def unpack(frame: bytes) -> Any:
    """Decode one frame; anything that is not msgpack (or a malformed array) is a ``RequestError``."""
    if not isinstance(frame, bytes | bytearray | memoryview):
        raise RequestError(f"expected a binary msgpack frame, got a {type(frame).__name__} frame")
    try:
        return msgpack.unpackb(frame, object_hook=_decode)
    except RequestError:
        raise
    except Exception as e:  # noqa: BLE001 - msgpack raises several types (ExtraData, FormatError, ...)
        raise RequestError(f"frame is not a msgpack message ({type(e).__name__}: {e})") from None


# -- images ---------------------------------------------------------------------------------------
def resize_with_pad(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """openpi's ``image_tools.resize_with_pad`` for one uint8 HWC image: scale (PIL bilinear) to fit
    inside height x width keeping the aspect ratio, then centre on a black canvas."""
    h, w = image.shape[:2]
    if (h, w) == (height, width):
        return image
    from PIL import Image

    ratio = max(w / width, h / height)
    rh, rw = int(h / ratio), int(w / ratio)
    small = np.asarray(Image.fromarray(np.ascontiguousarray(image)).resize((rw, rh), resample=Image.BILINEAR))
    out = np.zeros((height, width, image.shape[2]), dtype=image.dtype)
    top, left = max(0, int((height - rh) / 2)), max(0, int((width - rw) / 2))
    out[top:top + rh, left:left + rw] = small
    return out


# -- observations ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Prepared:
    """A validated request in the policy's layout."""
    images: np.ndarray        # uint8 (B, V, 3, H, W)
    proprio: np.ndarray       # float32 (B, P)
    instruction: list[str]
    batched: bool             # False: an openpi single observation, the reply drops the batch axis
    seed: int | None = None   # SEED_KEY: this request's noise seed


def request_seed(obs: Mapping) -> int | None:
    """The request's ``SEED_KEY`` (None when absent); anything but an int in [0, 2**63) is a RequestError."""
    if SEED_KEY not in obs:
        return None
    s = obs[SEED_KEY]
    if isinstance(s, bool | np.bool_) or not isinstance(s, int | np.integer) or not 0 <= int(s) < SEED_LIMIT:
        raise RequestError(f"{SEED_KEY!r} must be an int in [0, 2**63), got {s!r}")
    return int(s)


def check_keys(cameras: Sequence[str], keys: Mapping | None) -> tuple[tuple[str, ...], tuple[str, ...], dict]:
    """The key map's own checks (no policy needed, so a server fails on them before loading anything):
    (cameras, image keys, keys)."""
    keys = dict(DEFAULT_KEYS if keys is None else keys)
    unknown = sorted(set(keys) - set(DEFAULT_KEYS))
    missing = sorted(set(DEFAULT_KEYS) - set(keys))
    if unknown or missing:
        raise ValueError(f"keys must have exactly {sorted(DEFAULT_KEYS)}; unknown {unknown}, missing {missing}")
    image_keys = keys["images"]
    if isinstance(image_keys, str) or not isinstance(image_keys, Sequence):
        raise TypeError(f"keys.images must be a list of request keys, one per camera, got {image_keys!r}")
    cameras, image_keys = tuple(str(c) for c in cameras), tuple(str(k) for k in image_keys)
    if len(image_keys) != len(cameras):
        raise ValueError(f"keys.images has {len(image_keys)} keys {list(image_keys)} for {len(cameras)} cameras "
                         f"{list(cameras)}: one request key per camera, in the same order")
    every = [*image_keys, str(keys["state"]), str(keys["prompt"])]
    if len(set(every)) != len(every) or RESET_KEY in every or SEED_KEY in every:
        raise ValueError(f"request keys must be distinct and not {RESET_KEY!r} or {SEED_KEY!r}, got {every}")
    return cameras, image_keys, keys


@dataclass(frozen=True)
class ObsSpec:
    """What a request must hold: one image key per camera (policy view order), the state key and the
    prompt key, the policy's image size and state width."""
    cameras: tuple[str, ...]
    image_keys: tuple[str, ...]
    state_key: str
    prompt_key: str
    image_hw: tuple[int, int]
    state_dim: int
    default_prompt: str | None = None
    max_batch: int = 32

    @classmethod
    def build(cls, *, num_views: int, image_hw: Sequence[int], state_dim: int,
              cameras: Sequence[str] = DEFAULT_CAMERAS, keys: Mapping | None = None,
              default_prompt: str | None = None, max_batch: int = 32) -> ObsSpec:
        if len(cameras) != int(num_views):
            raise ValueError(f"the policy takes {num_views} views but {len(cameras)} cameras are configured "
                             f"{list(cameras)}: set cameras (and keys.images) to the policy's view order")
        cameras, image_keys, keys = check_keys(cameras, keys)
        if int(max_batch) < 1:
            raise ValueError(f"max_batch must be >= 1, got {max_batch}")
        return cls(cameras, image_keys, str(keys["state"]), str(keys["prompt"]),
                   (int(image_hw[0]), int(image_hw[1])), int(state_dim),
                   None if default_prompt is None else str(default_prompt), int(max_batch))

    @property
    def keys(self) -> dict:
        return {"images": dict(zip(self.cameras, self.image_keys)), "state": self.state_key,
                "prompt": self.prompt_key}

    def _state(self, obs: Mapping) -> tuple[np.ndarray, bool]:
        if self.state_key not in obs:
            raise RequestError(self._missing(obs, self.state_key))
        s = obs[self.state_key]
        s = np.asarray(s) if isinstance(s, list | np.ndarray | np.generic | float | int) else None
        if s is None or s.dtype.kind not in "iuf":
            raise RequestError(f"{self.state_key!r} must be a numeric array of {self.state_dim} values "
                               f"(or (B, {self.state_dim}) batched)")
        if s.ndim not in (1, 2) or s.shape[-1] != self.state_dim:
            raise RequestError(f"{self.state_key!r} must have shape ({self.state_dim},) or (B, {self.state_dim}), "
                               f"got {s.shape}: the policy was trained on {self.state_dim}-d proprio")
        if s.ndim == 2 and not 1 <= s.shape[0] <= self.max_batch:
            raise RequestError(f"a batched request holds 1 to max_batch={self.max_batch} observations, "
                               f"got {s.shape[0]}")
        if not np.all(np.isfinite(s)):
            raise RequestError(f"{self.state_key!r} has non-finite values")
        return s.astype(np.float32), s.ndim == 2

    def _image(self, obs: Mapping, key: str, batch: int | None) -> np.ndarray:
        if key not in obs:
            raise RequestError(self._missing(obs, key))
        im = obs[key]
        want = "(H, W, 3)" if batch is None else f"(B={batch}, H, W, 3)"
        if not isinstance(im, np.ndarray):
            raise RequestError(f"{key!r} must be a uint8 numpy array {want}, got {type(im).__name__}")
        if im.dtype != np.uint8:
            raise RequestError(f"{key!r} must be uint8 {want} (RGB 0-255), got dtype {im.dtype}; "
                               f"convert float images with (255 * img).astype(np.uint8)")
        ok = im.ndim == 3 if batch is None else (im.ndim == 4 and im.shape[0] == batch)
        if not ok or im.shape[-1] != 3 or 0 in im.shape:
            raise RequestError(f"{key!r} must be uint8 {want} (channels last, any H and W), got shape {im.shape}")
        h, w = self.image_hw
        frames = im[None] if batch is None else im
        # (n, H, W, 3) at any size -> (n, 3, h, w) at the policy's size
        return np.stack([resize_with_pad(f, h, w) for f in frames]).transpose(0, 3, 1, 2)

    def _prompt(self, obs: Mapping, batch: int | None) -> list[str]:
        if self.prompt_key not in obs:
            if self.default_prompt is None:
                raise RequestError(self._missing(obs, self.prompt_key))
            return [self.default_prompt] * (batch or 1)
        p = obs[self.prompt_key]
        if batch is None:
            if not isinstance(p, str):
                raise RequestError(f"{self.prompt_key!r} must be a string, got {type(p).__name__}")
            return [str(p)]
        p = list(p) if isinstance(p, list | np.ndarray) else p
        if not isinstance(p, list) or len(p) != batch or not all(isinstance(x, str) for x in p):
            raise RequestError(f"{self.prompt_key!r} of a batched request must be a list of {batch} strings")
        return [str(x) for x in p]

    def _missing(self, obs: Mapping, key: str) -> str:
        return (f"missing key {key!r}; a request needs {list(self.image_keys)} (uint8 HWC images), "
                f"{self.state_key!r} ({self.state_dim} floats) and {self.prompt_key!r} (str); got {sorted(obs)}")

    def prepare(self, obs: Any) -> Prepared:
        """Validate a decoded request and bring it to the policy's layout (resizing the images)."""
        if not isinstance(obs, Mapping):
            raise RequestError(f"a request must be a msgpack map of observation keys, got {type(obs).__name__}")
        if not all(isinstance(k, str) for k in obs):
            raise RequestError(f"request keys must be strings, got {sorted(map(repr, obs))}")
        state, batched = self._state(obs)
        b = state.shape[0] if batched else None
        images = np.stack([self._image(obs, k, b) for k in self.image_keys], axis=1)  # (n, V, 3, h, w)
        prompt = self._prompt(obs, b)
        return Prepared(np.ascontiguousarray(images), state.reshape(len(prompt), self.state_dim), prompt, batched,
                        request_seed(obs))


def error_kind(message: str) -> str | None:
    """The kind of an error text frame (``bad_request``, ``busy``, ``server_error``), or None."""
    head = message.split(":", 1)[0]
    return head if head in ERROR_KINDS else None
