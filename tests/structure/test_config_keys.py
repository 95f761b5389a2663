"""The one list of result-neutral keys (uvt.core.config.RESULT_NEUTRAL_KEYS) is what Hydra's job
directory names leave out (conf/hydra/default.yaml cannot import it, so it is checked here)."""

from pathlib import Path

from omegaconf import OmegaConf

from uvt.core.config import hydra_exclude_keys

CONF = Path(__file__).resolve().parents[2] / "conf"


def test_hydra_exclude_keys_follow_the_result_neutral_keys():
    hydra = OmegaConf.load(CONF / "hydra" / "default.yaml")
    listed = list(hydra.job.config.override_dirname.exclude_keys)
    assert sorted(listed) == sorted(hydra_exclude_keys()), (
        "conf/hydra/default.yaml exclude_keys must be uvt.core.config.hydra_exclude_keys(): "
        f"missing {sorted(set(hydra_exclude_keys()) - set(listed))}, "
        f"extra {sorted(set(listed) - set(hydra_exclude_keys()))}")
