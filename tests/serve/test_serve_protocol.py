"""uvt.serve.protocol: openpi's wire format both ways, no pickle/object arrays, resize_with_pad as
openpi's, and request validation that names the key and the expected shape/dtype."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from openpi_client import image_tools, msgpack_numpy
from serve_helpers import IMG, P, openpi_obs

from uvt.serve.protocol import ObsSpec, RequestError, pack, resize_with_pad, unpack


def spec(**kw) -> ObsSpec:
    return ObsSpec.build(num_views=2, image_hw=(IMG, IMG), state_dim=P, **kw)


def test_wire_format_is_openpis_in_both_directions():
    msg = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "b": np.uint8(7), "c": [np.zeros(2, np.int64), "x"],
           "d": {"e": np.array([True, False])}, "s": "prompt", "f": 1.5}
    for decoded in (msgpack_numpy.unpackb(pack(msg)), unpack(msgpack_numpy.packb(msg))):
        assert decoded["a"].dtype == np.float32 and np.array_equal(decoded["a"], msg["a"])
        assert decoded["b"] == 7 and decoded["b"].dtype == np.uint8
        assert np.array_equal(decoded["c"][0], np.zeros(2, np.int64)) and decoded["c"][1] == "x"
        assert np.array_equal(decoded["d"]["e"], [True, False]) and decoded["s"] == "prompt" and decoded["f"] == 1.5


def test_frames_that_are_not_plain_data_are_refused():
    with pytest.raises(TypeError, match="object"):
        pack({"x": np.array([object()], dtype=object)})
    # An object array crafted by hand (what a pickle-based encoder would send) never decodes.
    crafted = msgpack.packb({"x": {b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": "|O", b"shape": [1]}})
    with pytest.raises(RequestError, match="dtype object is not allowed"):
        unpack(crafted)
    short = msgpack.packb({"x": {b"__ndarray__": True, b"data": b"\0" * 3, b"dtype": "<f4", b"shape": [2]}})
    with pytest.raises(RequestError, match="needs 8 bytes, got 3"):
        unpack(short)
    with pytest.raises(RequestError, match="not a msgpack message"):
        unpack(b"\xc1 certainly not msgpack")
    with pytest.raises(RequestError, match="binary"):
        unpack("a text frame")


@pytest.mark.parametrize("src,dst", [((224, 224), (32, 32)), ((480, 640), (32, 32)), ((20, 50), (32, 32)),
                                     ((32, 48), (24, 40)), ((32, 32), (32, 32))])
def test_resize_with_pad_matches_openpi(src, dst):
    im = np.random.default_rng(0).integers(0, 256, (*src, 3), dtype=np.uint8)
    ours = resize_with_pad(im, *dst)
    theirs = image_tools.resize_with_pad(im[None], *dst)[0]
    assert ours.shape == (*dst, 3) and ours.dtype == np.uint8
    assert np.array_equal(ours, theirs)


def test_prepare_resizes_stacks_views_and_casts_state():
    rng = np.random.default_rng(0)
    obs = openpi_obs(rng, hw=(224, 160))
    req = spec().prepare(obs)
    assert req.images.shape == (1, 2, 3, IMG, IMG) and req.images.dtype == np.uint8 and not req.batched
    wrist = image_tools.resize_with_pad(obs["observation/wrist_image"], IMG, IMG).transpose(2, 0, 1)
    assert np.array_equal(req.images[0, 1], wrist)
    assert req.proprio.dtype == np.float32 and req.proprio.shape == (1, P) and req.instruction == [obs["prompt"]]
    batched = {k: np.stack([v] * 3) if k != "prompt" else [v] * 3 for k, v in obs.items()}
    b = spec().prepare(batched)
    assert b.batched and b.images.shape == (3, 2, 3, IMG, IMG) and b.instruction == [obs["prompt"]] * 3


@pytest.mark.parametrize("change,match", [
    (lambda o: o.pop("observation/wrist_image"), "missing key 'observation/wrist_image'"),
    (lambda o: o.pop("prompt"), "missing key 'prompt'"),
    (lambda o: o.update({"observation/image": o["observation/image"].astype(np.float32) / 255}),
     "'observation/image' must be uint8 .* got dtype float32"),
    (lambda o: o.update({"observation/image": o["observation/image"].transpose(2, 0, 1)}),
     r"'observation/image' must be uint8 \(H, W, 3\).*got shape \(3, 32, 32\)"),
    (lambda o: o.update({"observation/state": np.zeros(8)}),
     r"'observation/state' must have shape \(9,\) or \(B, 9\), got \(8,\)"),
    (lambda o: o.update({"observation/state": np.array(["a"] * P)}), "must be a numeric array of 9 values"),
    (lambda o: o.update({"prompt": 3}), "'prompt' must be a string"),
])
def test_bad_requests_name_the_key_and_what_is_expected(change, match):
    obs = openpi_obs(np.random.default_rng(0))
    change(obs)
    with pytest.raises(RequestError, match=match):
        spec().prepare(obs)


def test_batched_request_limits_and_default_prompt():
    obs = openpi_obs(np.random.default_rng(0))
    batched = {k: np.stack([v] * 3) if k != "prompt" else ["a", "b"] for k, v in obs.items()}
    with pytest.raises(RequestError, match="list of 3 strings"):
        spec().prepare(batched)
    batched["prompt"] = ["a"] * 3
    with pytest.raises(RequestError, match="1 to max_batch=2"):
        spec(max_batch=2).prepare(batched)
    obs.pop("prompt")
    assert spec(default_prompt="lift the red cube").prepare(obs).instruction == ["lift the red cube"]


def test_key_map_is_checked_at_start_up():
    with pytest.raises(ValueError, match="takes 2 views but 1 cameras"):
        spec(cameras=["agentview"])
    with pytest.raises(ValueError, match="keys.images has 1 keys"):
        spec(keys={"images": ["image"], "state": "state", "prompt": "prompt"})
    with pytest.raises(ValueError, match="distinct"):
        spec(keys={"images": ["image", "image"], "state": "state", "prompt": "prompt"})
    with pytest.raises(ValueError, match="missing \\['prompt'\\]"):
        spec(keys={"images": ["a", "b"], "state": "state"})
    custom = spec(cameras=["front", "wrist"], keys={"images": ["cam_high", "cam_wrist"], "state": "qpos",
                                                     "prompt": "task"})
    assert custom.keys == {"images": {"front": "cam_high", "wrist": "cam_wrist"}, "state": "qpos", "prompt": "task"}
