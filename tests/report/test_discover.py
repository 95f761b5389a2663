"""uvt.report.discover expands a sweep's grid as Hydra's basic sweeper does."""

from omegaconf import OmegaConf

from uvt.report.discover import sweep_grid


def test_a_command_line_sweep_replaces_the_sweepers_params_for_its_key(tmp_path):
    mr = {"hydra": {"sweeper": {"_target_": "hydra._internal.core_plugins.basic_sweeper.BasicSweeper",
                                "params": {"target": "action,uvt", "seed": "0,1,2"}},
                    "overrides": {"task": ["+sweep=s", "target=uvt", "seed=0,1"]}}}
    OmegaConf.save(OmegaConf.create(mr), tmp_path / "multirun.yaml")
    points, why = sweep_grid(tmp_path)
    assert why is None
    assert sorted(p.dirname for p in points) == ["+sweep=s,seed=0,target=uvt", "+sweep=s,seed=1,target=uvt"]
    # without the command-line sweep, the params' whole grid
    mr["hydra"]["overrides"]["task"] = ["+sweep=s"]
    OmegaConf.save(OmegaConf.create(mr), tmp_path / "multirun.yaml")
    assert len(sweep_grid(tmp_path)[0]) == 6
