"""Config composition: every group option composes, experiments compose, bad input fails clearly."""

import pytest
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from helpers import CONF, compose
from uvt.core.config import to_plain


def compose_h(overrides):
    return compose(overrides, hydra=True)


# Groups that are selected in conf/train.yaml's defaults list (others are optional add-ons).
GROUPS = sorted(p.name for p in CONF.iterdir() if p.is_dir() and p.name not in {"hydra", "experiment"})


def _options(group):
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


@pytest.mark.parametrize("group", GROUPS)
def test_every_group_option_composes(group):
    defaults = to_plain(OmegaConf.load(CONF / "train.yaml").defaults, resolve=False)
    in_defaults = any(isinstance(d, dict) and group in d for d in defaults)
    for option in _options(group):
        cfg = compose_h([f"{group}={option}" if in_defaults else f"+{group}={option}"])
        assert group in cfg


@pytest.mark.parametrize("experiment", _options("experiment"))
def test_every_experiment_composes(experiment):
    cfg = compose_h([f"+experiment={experiment}"])
    assert cfg.run_name


def test_unknown_key_fails_with_hydra_message():
    with pytest.raises(ConfigCompositionException, match="no_such_key"):
        compose_h(["mvae.no_such_key=1"])


def test_wrong_group_choice_names_valid_options():
    with pytest.raises(ConfigCompositionException, match=r"(?s)mvae.*release"):
        compose_h(["mvae=nope"])


def test_paper_preset_uses_unweighted_sum():
    cfg = compose_h(["mvae=paper"])
    loss = cfg.mvae.loss
    assert (loss.action_weight, loss.code_weight, loss.kl_weight, loss.reduction) == (1.0, 1.0, 1.0, "sum")
    assert cfg.mvae.model.latent_dim == 32
