"""`python -m uvt.report`: tables, CIs, the missing list, CSVs and plots.

The fake sweep (fake_runs.py) is made of the files a real run writes, by the writers that write them.
One real tiny multirun (two seeds of the smoke chain) checks the report against the pipeline's own
numbers.
"""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from report.fake_runs import BASE, COUNTS, ROOT, _compose, _job, _score, md_rows
from scipy import stats

from uvt.eval.metrics import wilson_interval
from uvt.report import ReportError, build_report, student_t_interval
from uvt.report.__main__ import main as report_main


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """2 methods x 2 seeds x 2 budgets (+ a failed job, a running single-seed two-head job, and a grid
    point that was never launched) under one sweep root with Hydra's multirun.yaml."""
    root = tmp_path_factory.mktemp("rep") / "sweeps" / "abl"
    prefix = "data.tasks=[Lift,Stack],eval.every_steps=[4]"
    for target in ("action", "uvt"):
        for seed in (0, 1):
            _job(root, f"{prefix},seed={seed},target={target}", [f"seed={seed}", f"target={target}"],
                 {s: COUNTS[(target, seed, s)] for s in (4, 8)})
    _job(root, f"{prefix},seed=2,target=action", ["seed=2", "target=action"], {}, state="failed")
    _job(root, f"{prefix},seed=0,target=two_head", ["seed=0", "target=two_head"],
         {4: COUNTS[("two_head", 0, 4)]}, state="running")
    # the sweep root: target from the sweeper's params, seed from the command line (grid: 2 x 3 points)
    mr = _compose(BASE, hydra=True)
    mr.hydra.sweeper.params = {"target": "action,uvt"}
    mr.hydra.overrides.task = [*BASE, "seed=0,1,2"]
    OmegaConf.save(mr, root / "multirun.yaml")
    rep = build_report([root], command="python -m uvt.report test")
    return root, rep


def _summary_row(rep, method, task, step, pert="none"):
    want = (method, task, step, pert)
    rows = [r for r in rep.summary.to_dict("records") if (r["method"], r["task"], r["step"], r["perturbation"]) == want]
    assert len(rows) == 1, (method, task, step, rows)
    return rows[0]


def _expected_t(values):
    mean = sum(values) / len(values)
    lo, hi = stats.t.interval(0.95, len(values) - 1, loc=mean, scale=stats.sem(values))
    return mean, max(0.0, lo), min(1.0, hi)


def test_methods_come_from_the_config(sweep):
    _, rep = sweep
    assert rep.methods == ["action / flow_matching", "two_head+univla_like / flow_matching",
                           "uvt+univla_like / flow_matching"]
    assert rep.extras == []          # seeds, paths and eval settings never split methods
    assert rep.labels["action / flow_matching"]["lam"] == "-"


@pytest.mark.parametrize("target", ["action", "uvt"])
@pytest.mark.parametrize("step", [4, 8])
@pytest.mark.parametrize("task", ["Lift", "Stack", "(suite)"])
def test_mean_and_student_t_ci_over_seeds(sweep, target, step, task):
    _, rep = sweep
    method = f"{target}+univla_like / flow_matching" if target == "uvt" else f"{target} / flow_matching"
    per_seed = []
    for seed in (0, 1):
        c = COUNTS[(target, seed, step)]
        per_seed.append(_score(c if task == "(suite)" else {task: c[task]}))
    row = _summary_row(rep, method, task, step)
    mean, lo, hi = _expected_t(per_seed)
    assert (row["n_seeds"], row["seeds"], row["ci"]) == (2, (0, 1), "student_t")
    assert row["per_seed"] == pytest.approx(per_seed)      # numbers, not a string
    assert row["mean"] == pytest.approx(mean) and row["ci_low"] == pytest.approx(lo)
    assert row["ci_high"] == pytest.approx(hi)


def test_method_labels_name_only_what_tells_runs_apart(tmp_path):
    from uvt.report import Run, assign_methods
    from uvt.report.runs import plain_config

    variants = [["target=action"], ["target=uvt", "target.decode_weight=0.5"], ["target=uvt", "target.decode_weight=1"],
                ["target=two_head", "lam=villax_like"], ["target=two_head"], ["target=action", "backbone=tiny_qwen"],
                ["target=uvt", "target.decode_weight=1.0"]]
    runs = []
    for i, ov in enumerate(variants):
        cfg, raw = plain_config(_compose([*BASE, f"seed={i}", *ov]))
        runs.append(Run(tmp_path / str(i), cfg, raw))
    runs[0].config["added_later"] = 1     # a key only some runs have (the config tree grew) splits nothing
    extras = assign_methods(runs)
    assert extras == ["backbone", "target.decode_weight"]
    assert [r.method for r in runs] == [
        "action / flow_matching / backbone=tiny_paligemma",
        "uvt+univla_like / flow_matching / backbone=tiny_paligemma / target.decode_weight=0.5",
        "uvt+univla_like / flow_matching / backbone=tiny_paligemma / target.decode_weight=1",
        "two_head+villax_like / flow_matching / backbone=tiny_paligemma",
        "two_head+univla_like / flow_matching / backbone=tiny_paligemma",
        "action / flow_matching / backbone=tiny_qwen",
        "uvt+univla_like / flow_matching / backbone=tiny_paligemma / target.decode_weight=1"]   # 1.0 == 1
    # the action baseline has no gamma: its cell is "-", not a default copied from another target
    assert runs[0].label["target.decode_weight"] == "-"
    # --ignore merges what a key would split
    assert assign_methods(runs, ignore=("seed", "eval", "paths", "target.decode_weight")) == ["backbone"]


def test_single_seed_falls_back_to_the_runs_wilson_interval(sweep):
    _, rep = sweep
    c = COUNTS[("two_head", 0, 4)]["Lift"]
    row = _summary_row(rep, "two_head+univla_like / flow_matching", "Lift", 4)
    assert (row["n_seeds"], row["ci"]) == (1, "wilson_1_seed")
    assert (row["ci_low"], row["ci_high"]) == pytest.approx(wilson_interval(c[1] + 0.5 * c[2], c[0]))
    md = rep.files["report"].read_text()
    assert f"{100 * row['mean']:.1f} [{100 * row['ci_low']:.1f}, {100 * row['ci_high']:.1f}]†" in md


def test_student_t_interval_matches_scipy():
    vals = [0.2, 0.35, 0.5]
    assert student_t_interval(vals) == pytest.approx(
        (sum(vals) / 3, *stats.t.interval(0.95, 2, loc=sum(vals) / 3, scale=stats.sem(vals))))
    assert student_t_interval([0.1, 0.1]) == pytest.approx((0.1, 0.1, 0.1))   # no spread: a point
    with pytest.raises(ValueError, match="at least 2"):
        student_t_interval([0.5])


def test_table_iii_and_table_i_layout(sweep):
    _, rep = sweep
    md = rep.files["report"].read_text()
    t3 = md_rows(md.split("## Table III layout")[1].split("\n## ")[0])
    assert t3[0] == ["target", "LAM", "head", "seeds", "@ 4 steps", "@ 8 steps"]
    assert [r[0] for r in t3[1:]] == ["action", "two_head", "uvt"]   # the paper's order
    r = _summary_row(rep, "uvt+univla_like / flow_matching", "(suite)", 8)
    assert t3[3][5] == f"{100 * r['mean']:.1f} [{100 * r['ci_low']:.1f}, {100 * r['ci_high']:.1f}]"
    assert t3[2][5] == "—"                 # the running two-head job has no step-8 evaluation yet
    t1 = md_rows(md.split("## Table I layout")[1].split("\n## ")[0])
    assert t1[0] == ["head", "target", "LAM", "seeds", "Lift @ 4", "Lift @ 8", "Stack @ 4", "Stack @ 8", "suite @ 4",
                     "suite @ 8"]
    assert "Perturbed" not in md            # no perturbed results, no perturbed block
    assert "\n## Success vs training step" in md and "(success_vs_step.png)" in md
    assert "python -m uvt.report test" in md


def test_missing_and_unfinished_are_listed(sweep):
    root, rep = sweep
    md = rep.files["report"].read_text()
    missing = md_rows(md.split("## Missing / unfinished")[1].split("\n## ")[0])
    prefix = "data.tasks=[Lift,Stack],eval.every_steps=[4]"
    assert [f"{prefix},seed=2,target=action", "status.json: failed: RuntimeError: boom"] in missing
    assert [f"{prefix},seed=0,target=two_head", "not evaluated at step 8 yet (eval/results_8.csv missing)"] in missing
    assert any("status.json: running" in why for _where, why in missing[1:])
    # the grid point target=uvt, seed=2 was never launched: named with the directory Hydra would give it
    grid = [i for i in rep.issues if i.kind == "grid"]
    assert [Path(i.where).name for i in grid] == [f"{prefix},seed=2,target=uvt"]
    assert "seed=2, target=uvt" in grid[0].why and "never launched" in grid[0].why
    assert "6 grid point(s)" in md
    with rep.files["missing"].open() as f:
        kinds = sorted(r["kind"] for r in csv.DictReader(f))
    # failed (state) + its lost budgets (one line), running (state) + its lost budget, the grid point
    assert kinds == ["budget", "budget", "grid", "state", "state"]


def test_csvs_are_tidy_and_complete(sweep):
    root, rep = sweep
    with rep.files["success_by_run"].open() as f:
        rows = list(csv.DictReader(f))
    # 2 methods x 2 seeds x 2 steps + the two-head run's one step; 2 tasks + the pooled suite row each
    assert len(rows) == (2 * 2 * 2 + 1) * 3
    assert {"method", "task", "suite", "step", "seed", "success", "n_trials", "full", "half", "ci_low", "ci_high",
            "run_dir"} <= set(rows[0])
    want = ("action / flow_matching", "1", "8", "Stack")
    r = next(r for r in rows if (r["method"], r["seed"], r["step"], r["task"]) == want)
    assert (int(r["n_trials"]), int(r["full"]), int(r["half"])) == COUNTS[("action", 1, 8)]["Stack"]
    assert float(r["success"]) == pytest.approx(_score({"Stack": COUNTS[("action", 1, 8)]["Stack"]}))
    with rep.files["success_summary"].open() as f:
        summ = list(csv.DictReader(f))
    assert len(summ) == (2 * 2 + 1) * 3
    with rep.files["table_III"].open() as f:
        t3 = list(csv.DictReader(f))
    assert [r["target"] for r in t3] == ["action", "two_head", "uvt"]
    expected = _summary_row(rep, "action / flow_matching", "(suite)", 4)
    assert float(t3[0]["(suite)@4 mean"]) == pytest.approx(expected["mean"])
    with rep.files["runs"].open() as f:
        runs = {Path(r["run_dir"]).name: r for r in csv.DictReader(f)}
    assert len(runs) == 6
    assert runs["data.tasks=[Lift,Stack],eval.every_steps=[4],seed=2,target=action"]["state"] == "failed"


def test_how_episodes_end_pools_the_seeds_reasons(sweep):
    root, rep = sweep
    # the fake episodes end in success (full) or timeout (the rest, half successes included)
    full = sum(COUNTS[("action", s, 4)][t][1] for s in (0, 1) for t in ("Lift", "Stack"))
    n = sum(COUNTS[("action", s, 4)][t][0] for s in (0, 1) for t in ("Lift", "Stack"))
    with rep.files["outcomes"].open() as f:
        rows = [r for r in csv.DictReader(f) if (r["method"], r["step"]) == ("action / flow_matching", "4")]
    got = {r["reason"]: (int(r["count"]), float(r["share"])) for r in rows}
    assert got == {"success": (full, pytest.approx(full / n)), "timeout": (n - full, pytest.approx(1 - full / n))}
    assert {(r["seeds"], r["episodes"]) for r in rows} == {("2", str(n))}
    text = rep.files["report"].read_text()
    table = md_rows(text.split("## How episodes end")[1].split("## ")[0])
    assert table[0][:6] == ["method", "step", "seeds", "episodes", "success %", "timeout %"]
    assert ["action / flow_matching", "4", "2", str(n), f"{100 * full / n:.1f}", f"{100 - 100 * full / n:.1f}"] \
        in table


def test_reasons_cell_round_trips_and_bad_cells_are_named():
    from uvt.eval.metrics import format_reasons, parse_reasons

    assert parse_reasons(format_reasons({"timeout": 7, "success": 3})) == {"success": 3, "timeout": 7}
    assert parse_reasons("") == {} and parse_reasons(None) == {}
    with pytest.raises(ValueError, match="'timeout7' is not <reason>:<count>"):
        parse_reasons("success:3 timeout7")


def test_plot_is_a_png(sweep):
    _, rep = sweep
    png = rep.files["plot"]
    assert png.name == "success_vs_step.png" and png.parent == rep.out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_default_out_dir_and_cli(sweep, tmp_path, capsys):
    root, _ = sweep
    out = tmp_path / "cli"
    assert report_main([str(root), "--out", str(out), "--strict"]) == 1       # --strict: something is missing
    assert (out / "report.md").is_file() and (out / "success_vs_step.png").is_file()
    assert f"python -m uvt.report {root} --out {out} --strict" in (out / "report.md").read_text()
    assert "wrote" in capsys.readouterr().err
    # --finished-only drops the running two-head job (and says so)
    rep = build_report([root], tmp_path / "fin", finished_only=True)
    assert not any(m.startswith("two_head") for m in rep.summary["method"])
    assert any("--finished-only" in i.why for i in rep.issues)
    assert build_report([root / "data.tasks=[Lift,Stack],eval.every_steps=[4],seed=0,target=uvt"]).out == \
        root / "data.tasks=[Lift,Stack],eval.every_steps=[4],seed=0,target=uvt" / "report"


def test_a_dir_without_runs_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    with pytest.raises(ReportError, match=r"empty: no runs found.*\.hydra/config\.yaml.*metrics\.json"):
        build_report([tmp_path / "empty"])
    with pytest.raises(ReportError, match="nope: no such directory"):
        build_report([tmp_path / "nope"])
    assert report_main([str(tmp_path / "empty")]) == 2
    assert "no runs found" in capsys.readouterr().err


def test_perturbed_block_pools_the_perturbations(tmp_path):
    root = tmp_path / "pert"
    perts = list(_compose([*BASE, "eval=perturbed"]).eval.perturbations)
    assert perts[0] == "none" and len(perts) > 2
    counts = {0: {"Lift": (4, 2, 2), "Stack": (4, 1, 0)}, 1: {"Lift": (4, 4, 0), "Stack": (4, 0, 2)}}
    for seed in (0, 1):
        _job(root, f"seed={seed}", [f"seed={seed}", "eval=perturbed", "eval.every_steps=[]"], {8: counts[seed]},
             perturbations=perts[1:])
    rep = build_report([root])
    md = rep.files["report"].read_text()
    assert "### Perturbed evaluation (LIBERO-Plus-like block)" in md and "### Suite success by perturbation" in md
    assert [i.why for i in rep.issues] == []
    # camera episodes keep only half successes (see _job); the other perturbations repeat the counts
    per_seed = []
    for seed in (0, 1):
        n, full, half = counts[seed]["Lift"]
        k = len(perts) - 1
        per_seed.append(((k - 1) * (full + 0.5 * half) + 0.5 * full) / (k * n))
    row = _summary_row(rep, "uvt+univla_like / flow_matching", "Lift", 8, "(all perturbed)")
    mean, lo, hi = _expected_t(per_seed)
    assert (row["mean"], row["ci_low"], row["ci_high"]) == pytest.approx((mean, lo, hi))
    assert (rep.out / "success_vs_step_perturbed.png").is_file()


# -- one real tiny multirun -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def real_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real")
    env = {**os.environ, "UVT_CACHE": str(tmp / "cache"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, str(ROOT / "train.py"), "-m", "+experiment=smoke", "num_threads=1",
           f"paths.output_dir={tmp / 'out'}", "run_name=rep", "seed=0,1", "trainer.enable_progress_bar=false"]
    res = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return tmp / "out" / "sweeps" / "rep"


def test_report_on_a_real_two_seed_smoke_sweep(real_sweep):
    res = subprocess.run([sys.executable, "-m", "uvt.report", str(real_sweep)], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    out = real_sweep / "report"
    md = (out / "report.md").read_text()
    assert "Nothing: every run finished" in md and "2 grid point(s)" in md
    with (out / "success_summary.csv").open() as f:
        summ = [r for r in csv.DictReader(f) if r["task"] == "(suite)"]
    # the smoke policy trains 8 steps and is evaluated at the end (eval.at_end)
    assert [(r["method"], r["step"], r["seeds"]) for r in summ] == [("uvt+univla_like / flow_matching", "8", "0 1")]
    # the per-seed suite success is the pipeline's own eval_history; the CI is the t interval over them
    metrics = [json.loads(p.read_text()) for p in sorted(real_sweep.rglob("metrics.json"))]
    assert sorted(m["seed"] for m in metrics) == [0, 1]
    by_seed = {m["seed"]: m["metrics"]["policy/eval_history"] for m in metrics}
    for r in summ:
        vals = [by_seed[s][r["step"]] for s in (0, 1)]
        assert [float(v) for v in r["per_seed"].split()] == pytest.approx(vals)
        mean, lo, hi = _expected_t(vals) if len(set(vals)) > 1 else (vals[0], vals[0], vals[0])
        assert (float(r["mean"]), float(r["ci_low"]), float(r["ci_high"])) == pytest.approx((mean, lo, hi))
    assert (out / "success_vs_step.png").stat().st_size > 5000
    assert ["flow_matching", "uvt", "univla_like", "0 1"] in [r[:4] for r in md_rows(md)]
    assert not math.isnan(float(summ[0]["mean"]))


def test_a_job_dir_with_only_hydra_config_is_listed_as_never_started(tmp_path):
    # what `dry_run=true` leaves: Hydra's .hydra/ and nothing else
    from uvt.report.runs import Run, _check

    run = Run(path=tmp_path / "seed=0,variant=action", config=None)
    run.path.mkdir()
    assert run.state == "not started"
    _check(run)
    assert any("never started" in i.why for i in run.issues)
    (run.path / "checkpoints").mkdir()   # a killed training run is unfinished, not unstarted
    assert run.state == "unfinished"


def test_table_headers_drop_the_words_every_task_name_shares():
    from uvt.report.build import short_names

    libero = ["pick_up_the_black_bowl_on_the_stove_and_place_it_on_the_plate",
              "pick_up_the_black_bowl_next_to_the_ramekin_and_place_it_on_the_plate"]
    assert short_names(libero) == {libero[0]: "…on the stove…", libero[1]: "…next to the ramekin…"}
    assert short_names(["Lift", "Stack", "Door"]) == {"Lift": "Lift", "Stack": "Stack", "Door": "Door"}
    assert short_names(["TwoArmLift", "TwoArmLift"]) == {"TwoArmLift": "TwoArmLift"}
    # every name keeps at least one word of its own
    assert short_names(["put_bowl", "put_bowl_on_plate"]) == {"put_bowl": "…bowl",
                                                             "put_bowl_on_plate": "…bowl on plate"}
