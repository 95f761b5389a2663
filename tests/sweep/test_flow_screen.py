"""sweeps/flow_screen.yaml: the flow-head screen runs one change at a time on the main job's data,
schedule and upstream artifacts (docs/policy.md#uvt-on-the-flow-matching-head)."""

from omegaconf import OmegaConf
from sweep.test_sweeps import _compose, _points

from uvt.pipeline.graph import stage_artifacts
from uvt.sweep import checks as CK

CHANGES = {"uvt_flow_std": ("standardize", "per_dim"), "uvt_flow_tokens8": ("tokens", 8),
           "uvt_flow_decode_low_t": ("decode_time", "below")}


def upstream_keys(cfg) -> dict:
    return {name: r.key for name, r in stage_artifacts(cfg).items()}


def test_flow_screen_is_the_main_job_with_one_change_at_a_time():
    points = _points("flow_screen")
    variants = ("action", "uvt", *CHANGES)
    assert sorted(map(sorted, points)) == sorted(sorted([f"variant={v}", f"seed={s}"]) for v in variants
                                                 for s in (0, 1))
    main = _compose(["+experiment=uvt_pi05"])
    main_keys = upstream_keys(main)
    assert set(main_keys) == {"demos", "lam", "codes", "mvae", "targets"}
    for p in [q for q in points if "seed=0" in q] + [["variant=uvt", "seed=1"]]:
        c = _compose(["+sweep=flow_screen", *p])
        CK.check_choices(c, p)
        assert (c.head.name, c.backbone.name) == ("flow_matching", "tiny_paligemma")
        for key in ("data", "policy.max_steps", "eval.trials_per_task", "eval.tasks", "head", "backbone"):
            assert OmegaConf.select(c, key) == OmegaConf.select(main, key), key
        assert list(c.eval.every_steps) == [2000] and c.eval.at_end
        name = c.variant.name
        if name == "action":
            assert c.target.name == "action" and upstream_keys(c) == {"demos": main_keys["demos"]}
            continue
        # every UVT point reuses the main job's demos, LAM, codes, MVAE and u_t, whatever the policy seed
        assert upstream_keys(c) == main_keys
        changed = {k for k in c.target if c.target[k] != main.target[k]}
        if name == "uvt":
            assert changed == set()
        else:
            key, value = CHANGES[name]
            assert changed <= {key, "decode_t_max"} and c.target[key] == value
