"""`python -m uvt.report.results`: the results page from its spec, and the comparison verdicts.

The sweep is the fake one of test_report.py (configs composed by Hydra, evaluation tables written by
EvalResults.write), so every number the page shows is checked against the counts it was made from.
"""

import json
import os
import re
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml
from report.fake_runs import COUNTS, _job, _score, md_rows

from uvt.report import ReportError
from uvt.report.compare import pairs
from uvt.report.results import build_results, job_intervals, job_statuses, job_times, load_spec, machine_time
from uvt.report.results.analysis import AnalysisSection, render_analysis
from uvt.report.results.sections import Page
from uvt.report.results.times import times_line, untimed_done

ROOT = Path(__file__).resolve().parents[2]
PREFIX = "data.tasks=[Lift,Stack],eval.every_steps=[4]"


def test_compare_pairs_each_method_with_the_baseline_of_its_head():
    labels = {"action / reg": {"target": "action", "head": "reg"}, "uvt / reg": {"target": "uvt", "head": "reg"},
              "action / flow": {"target": "action", "head": "flow"}, "uvt / flow": {"target": "uvt", "head": "flow"}}
    assert set(pairs(labels, {"target": "action"}, [{"target": "uvt"}])) == {("uvt / reg", "action / reg"),
                                                                            ("uvt / flow", "action / flow")}
    with pytest.raises(ReportError, match="2 baselines"):
        pairs(labels, {"target": "action"}, [{"target": "uvt"}], within=())


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    """A fake repository root: one finished 2-seed sweep (action, uvt), a run kept under docs, an analysis
    output, and a spec with a section whose sweep was never run."""
    root = tmp_path_factory.mktemp("repo")
    sweep = root / "outputs" / "sweeps" / "abl"
    for target in ("action", "uvt"):
        for seed in (0, 1):
            d = _job(sweep, f"{PREFIX},seed={seed},target={target}", [f"seed={seed}", f"target={target}"],
                     {s: COUNTS[(target, seed, s)] for s in (4, 8)})
            st = json.loads((d / "status.json").read_text())
            # one after the other: none ran side by side
            st.update(seconds=100.0 + seed, total_seconds=200.0 + seed, attempt=2,
                      started=f"2026-01-0{seed + 1}T0{int(target == 'uvt')}:00:00",
                      finished=f"2026-01-0{seed + 1}T0{int(target == 'uvt')}:30:00",
                      machine={"host": "box", "cpu": "Test CPU", "cores": 2, "gpu": "none"})
            (d / "status.json").write_text(json.dumps(st))
    (root / "outputs" / "sweeps" / "later").mkdir(parents=True)     # launched dir, no job yet
    run = root / "docs" / "results" / "default_run"
    run.mkdir(parents=True)
    (run / "metrics.json").write_text(json.dumps({"stages": {"demos": {"hit": False, "seconds": 12.4},
                                                             "policy": {"hit": True, "seconds": 3.0}}}))
    (run / "results_8.md").write_text("| task | success |\n| --- | --- |\n| Lift | 55.0 % |\n")
    an = root / "outputs" / "one" / "analysis"
    an.mkdir(parents=True)
    tsne = {"n_points": 40, "spaces": {
        "u": {"dim": 32, "original": {"task": {"silhouette": 0.4, "knn_accuracy": 0.9, "knn_chance": 0.5, "classes": 2,
                                               "n": 40}}},
        "a": {"dim": 56, "original": {"task": {"silhouette": 0.1, "knn_accuracy": 0.95, "knn_chance": 0.5,
                                               "classes": 2, "n": 40}}}}}
    (an / "tsne.json").write_text(json.dumps(tsne))
    (an / "smoothness.json").write_text(json.dumps({"table": {
        "policy (uvt target)": {"msj": 1.0, "hf_fraction": 0.1, "trajectories": 5, "steps": 50},
        "demonstration": {"msj": 4.0, "hf_fraction": 0.2, "trajectories": 5, "steps": 50}}}))
    spec = {"title": "Results", "text": "Intro prose.", "sections": [
        {"id": "default_run", "kind": "run", "title": "Default run", "dir": "docs/results/default_run",
         "commands": ["python train.py +experiment=uvt_pi05"]},
        {"id": "abl", "kind": "report", "title": "Ablation", "dirs": ["outputs/sweeps/abl"], "tables": ["III", "I"],
         "commands": ["python train.py -m +sweep=abl"],
         "compare": {"baseline": {"target": "action"}, "against": [{"target": "uvt"}], "tasks": ["(suite)"]}},
        {"id": "later", "kind": "report", "title": "Later sweep", "dirs": ["outputs/sweeps/later"],
         "commands": ["python train.py -m +sweep=later"]},
        {"id": "analysis", "kind": "analysis", "title": "Analysis",
         "runs": [{"name": "one", "dir": "outputs/one"}, {"name": "two", "dir": "outputs/two", "do": ["tsne"]}]}],
        "claims": [{"claim": "UVT beats action early", "paper": "95.0 vs 78.8 (Table I)", "section": "abl",
                    "method": {"target": "uvt"}, "baseline": {"target": "action"}, "budget": "early"},
                   {"claim": "UVT beats action on Lift, late", "paper": "none", "section": "abl", "task": "Lift",
                    "method": {"target": "uvt"}, "baseline": {"target": "action"}, "budget": "late"},
                   {"claim": "u_t groups tasks", "paper": "t-SNE figure", "section": "analysis",
                    "measure": "clustering"}],
        "power": {"section": "abl", "budget": "early", "difference": 0.15, "seeds": [2, 3, 40],
                  "trials_per_task": [10, 100]}}
    (root / "docs" / "results.yaml").write_text(yaml.safe_dump(spec, sort_keys=False))
    page = build_results("docs/results.yaml", root=root)
    return root, page, page.read_text()


def test_page_layout_and_run_section(repo):
    root, page, text = repo
    assert page == root / "docs" / "results.md"
    heads = [line for line in text.splitlines() if line.startswith("## ")]
    assert heads == ["## Claims", "## Statistics", "## Default run", "## Ablation", "## Later sweep", "## Analysis"]
    assert "Intro prose." in text and "python train.py +experiment=uvt_pi05" in text
    run = md_rows(text.split("## Default run")[1].split("## Ablation")[0])
    assert ["demos", "computed", "12"] in run and ["policy", "cache hit", "3"] in run
    assert ["**sum**", "", "**15**"] in run
    assert "[8 steps](results/default_run/results_8.md)" in text       # the evaluation tables, linked
    top = text.split("## Default run")[0]
    assert re.search(r"Compute: the \d+ timed jobs on this page ran \*\*[^*]+\*\* of machine time", top)


def _suite(target, step):
    return [_score(COUNTS[(target, s, step)]) for s in (0, 1)]


def test_claims_table_names_the_paper_ours_the_regime_and_the_verdict(repo):
    _, _, text = repo
    rows = md_rows(text.split("## Claims")[1].split("## Statistics")[0])
    assert rows[0] == ["claim", "paper", "ours: Δ [whole-seed CI]", "Welch t-CI", "verdict", "baseline: regime",
                       "cell", "seeds × episodes", "§"]
    early, lift, cluster = rows[1:4]
    diff = 100 * (sum(_suite("uvt", 4)) - sum(_suite("action", 4))) / 2
    assert early[:2] == ["UVT beats action early", "95.0 vs 78.8 (Table I)"]
    assert early[2].startswith(f"{diff:+.1f} [") and early[3].startswith("[")
    # two seeds a side never decide, whatever the interval
    assert early[4] == "not resolved (2 vs 2 seeds)" and early[7] == "2 × 20 vs 2 × 20"
    base = 100 * sum(_suite("action", 4)) / 2
    assert early[5] == f"{base:.1f} % band" and early[6] == "suite @ 4" and early[8] == "[abl]"
    lift_diff = 100 * (sum(COUNTS[("uvt", s, 8)]["Lift"][1] + 0.5 * COUNTS[("uvt", s, 8)]["Lift"][2] for s in (0, 1))
                       - sum(COUNTS[("action", s, 8)]["Lift"][1] + 0.5 * COUNTS[("action", s, 8)]["Lift"][2]
                             for s in (0, 1))) / 20
    # the action baseline still rises from step 4 to 8 on Lift: the last budget is named by its step, not "late"
    assert lift[2].startswith(f"{lift_diff:+.1f} [") and lift[6] == "Lift @ 8" and lift[7] == "2 × 10 vs 2 × 10"
    # one MVAE: its seed-to-seed spread is unknown, whatever the numbers
    assert cluster[2] == "silhouette +0.300; k-NN acc. -0.050"
    assert cluster[4] == "not resolved (1 MVAE)" and cluster[7] == "1 MVAE × 40 points"
    assert "[abl]: #ablation" in text                       # the short links' targets, once
    assert "**Exploratory**" not in text                    # no design declared: nothing is beyond it


def test_the_page_opens_with_a_forest_plot_of_the_claims(repo):
    from uvt.report.results.claims import paper_delta

    root, _, text = repo
    claims = text.split("## Claims")[1]
    assert claims.index("![claims](results/claims_forest.png)") < claims.index("| claim |")    # before the table
    png = root / "docs" / "results" / "claims_forest.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert paper_delta("95.0 vs 78.8 (+16.2), Spatial, 10k (Tab. I, III)") == 16.2
    assert paper_delta("54 vs 38 (+16) %, real Lift Pot") == 16.0 and paper_delta("no number (Sec. I)") is None


def test_a_declared_design_keeps_the_runs_beyond_it_apart(repo):
    root, _, _ = repo
    spec = yaml.safe_load((root / "docs" / "results.yaml").read_text())
    spec["sections"][1]["design"] = {"seeds": [0], "episodes_per_task": 10, "budgets": [4, 8]}
    (root / "docs" / "design.yaml").write_text(yaml.safe_dump(spec))
    text = build_results("docs/design.yaml", out=root / "design.md", root=root).read_text()
    claims = text.split("## Claims")[1].split("## Statistics")[0]
    main, explore = claims.split("**Exploratory**")
    explore = "\n".join(ln if ln.startswith("|") else " ".join(ln.split()) for ln in explore.split("\n\n"))
    early = md_rows(main)[1]
    one = [_score(COUNTS[(t, 0, 4)]) for t in ("uvt", "action")]
    assert early[2].startswith(f"{100 * (one[0] - one[1]):+.1f} (") and early[3] == "—"    # one seed: no interval
    assert early[4] == "not resolved (1 vs 1 seeds)" and early[7] == "1 × 20 vs 1 × 20"
    assert "`action / flow_matching` seed 1" in explore and "`uvt+univla_like / flow_matching` seed 1" in explore
    assert md_rows(explore)[1][3] == "not resolved (2 vs 2 seeds)"     # every run: the page's usual numbers
    spec["sections"][1]["design"] = {"seeds": "0, 1"}
    (root / "docs" / "design.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ReportError, match=r"sections\[1\] \(abl\): 'design' must be a mapping with 'seeds'"):
        build_results("docs/design.yaml", out=root / "design.md", root=root)


def test_a_margin_qualifies_every_plain_not_resolved(repo, monkeypatch):
    import uvt.report.stats

    monkeypatch.setattr(uvt.report.stats, "MIN_SEEDS", 2)    # the fixture has two seeds a side
    root, _, _ = repo
    plain = build_results("docs/results.yaml", out=root / "plain.md", root=root).read_text()
    spec = yaml.safe_load((root / "docs" / "results.yaml").read_text())
    spec["margin"] = 0.99          # wider than any interval of these fake runs can be
    (root / "docs" / "margin.yaml").write_text(yaml.safe_dump(spec))
    text = build_results("docs/margin.yaml", out=root / "margin.md", root=root).read_text()

    def verdicts(t):
        claims = [r[4] for r in md_rows(t.split("## Claims")[1].split("## Statistics")[0])[1:]]
        cells = [r[-1] for r in md_rows(t.split("## Ablation")[1].split("## Later sweep")[0]) if "Δ" not in r[4]
                 and r[0].startswith("suite @")]
        return claims + cells

    before, after = verdicts(plain), verdicts(text)
    assert len(before) == len(after) and "not resolved" in before
    for b, a in zip(before, after):       # each plain one says what it rules out, where it rules out anything
        assert a == b or (b == "not resolved" and a in [f"not resolved; {w}" for w in ("within ±99", "no gain ≥ 99",
                                                                                          "no loss ≥ 99")])
    assert any(a != b for b, a in zip(before, after))
    assert "m = 99 points" in text.split("## Statistics")[1] and "m = " not in plain
    spec["margin"] = 0.30          # a power entry without its own difference sizes for the margin
    del spec["power"]["difference"]
    (root / "docs" / "margin.yaml").write_text(yaml.safe_dump(spec))
    text = build_results("docs/margin.yaml", out=root / "margin.md", root=root).read_text()
    assert "true difference of 30 points higher" in " ".join(text.split())
    spec["margin"] = 15
    (root / "docs" / "margin.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ReportError, match="'margin' must be a success-rate difference in \\(0, 1\\)"):
        build_results("docs/margin.yaml", out=root / "margin.md", root=root)


def test_power_section_is_computed_from_the_runs(repo):
    from uvt.report import collect
    from uvt.report.power import design, measure

    root, _, text = repo
    st = " ".join(text.split("### How many seeds and episodes")[1].split("## Default run")[0].split(" "))
    flat = " ".join(st.split())
    comp = measure(collect([root / "outputs" / "sweeps" / "abl"]), "early")
    sd = lambda v: f"{100 * v ** 0.5:.1f}"  # noqa: E731
    assert f"σ_seed = {sd(comp.seed)} points" in flat and f"σ_episode = {sd(comp.episode)} points" in flat
    table = design(comp, 0.15, [2, 3, 40], [10, 100])
    rows = {r[0]: r[1:] for r in md_rows(st) if r[0].isdigit()}
    assert sorted(rows, key=int) == ["2", "3", "40"]
    r = table[(table.seeds == 40) & (table.trials_per_task == 100)].iloc[0]
    assert rows["40"][1] == f"±{100 * r.half_width:.1f}, {100 * r.power:.0f} %"
    assert "Measured design (2 seeds × 10 trials per task)" in flat and "Cheapest design reaching 80 % power" in flat


def test_power_may_be_a_list_one_calculation_per_entry(repo):
    root, _, _ = repo
    spec = yaml.safe_load((root / "docs" / "results.yaml").read_text())
    spec["power"] = [{"section": "abl", "budget": "early", "difference": 0.15},
                     {"section": "abl", "budget": "late", "difference": 0.30},
                     {"section": "later", "difference": 0.15}]
    (root / "docs" / "two_powers.yaml").write_text(yaml.safe_dump(spec))
    text = build_results("docs/two_powers.yaml", out=root / "two_powers.md", root=root).read_text()
    st = " ".join(text.split("## Statistics")[1].split("## Default run")[0].split())
    assert st.count("### How many seeds and episodes") == 1
    assert st.count("Measured on [abl]") == 2
    assert "true difference of 15 points higher" in st and "true difference of 30 points higher" in st
    assert "Not computed: [later] has no evaluation yet." in st and "[later]: #later-sweep" in text


def test_report_section_tables_times_and_verdicts(repo):
    root, _, text = repo
    sec = text.split("## Ablation")[1].split("## Later sweep")[0]
    # the sweep's own report, next to the page
    assert (root / "docs" / "results" / "abl" / "report.md").is_file()
    assert "(results/abl/success_vs_step.png)" in sec
    # provenance is the section's footnote; wall time: the jobs' total_seconds (both attempts)
    note = " ".join(sec.split("[^abl]: ")[1].split())         # wrapped at 120 characters: joined again
    assert "**13 min 22 s** over the jobs that ended (4 done)" in note      # 2 x (200 + 201) s
    assert "2 cores of Test CPU, no GPU (host box) — 4 job(s)" in note
    assert "beside another job" not in sec           # the fixture's jobs ran one after the other
    # the suite cell of uvt at step 8 is the mean over seeds of the scores the counts give
    uvt8, act8 = _suite("uvt", 8), _suite("action", 8)
    assert f"{100 * sum(uvt8) / 2:.1f} [" in sec
    comps = md_rows(sec.split("**Comparisons**")[1])
    assert comps[0] == ["method − baseline", "cell", "Δ", "whole-seed CI", "Welch t-CI", "paired by init state",
                        "verdict"]
    row = next(r for r in comps if r[1] == "suite @ 8")
    assert row[0] == "uvt+univla_like − action"          # the head both use is left out
    assert row[2] == f"{100 * (sum(uvt8) - sum(act8)) / 2:+.1f}" and row[6] == "not resolved (2 vs 2 seeds)"
    # both sides ran the same 2 tasks x 10 init states: the paired difference has the same mean, 20 units
    assert float(row[5].split()[0]) == pytest.approx(float(row[2]), abs=0.11) and row[5].endswith("(20)")
    assert len([r for r in comps if r[1].startswith("suite @")]) == 2    # tasks: ["(suite)"] only
    csv = (root / "docs" / "results" / "abl" / "comparisons.csv").read_text().splitlines()
    assert csv[0].startswith("method,baseline,perturbation,suite,task,step,mean,base_mean") and len(csv) == 3


def test_jobs_run_side_by_side_are_named(tmp_path):
    """Two jobs of one host whose [started, finished] overlap are both counted as run side by side (with
    a job of another section too); a job on another host, or one that started as the other finished,
    is not. A job on fewer torch threads than cores says so in its machine line."""
    def job(name, host, start, end, threads=2):
        d = tmp_path / name
        d.mkdir()
        st = {"state": "done", "host": host, "started": f"2026-01-01T{start}", "finished": f"2026-01-01T{end}",
              "seconds": 60.0, "machine": {"host": host, "cpu": "Test CPU", "cores": 2, "gpu": "none",
                                           "torch_threads": threads}}
        (d / "status.json").write_text(json.dumps(st))
        return SimpleNamespace(path=d, status=st, restored=False, metrics={})

    a = job("a", "box", "00:00:00", "01:00:00", threads=1)
    b = job("b", "box", "00:30:00", "01:30:00", threads=1)      # overlaps a
    c = job("c", "box", "01:30:00", "02:00:00")                 # starts as b ends
    d = job("d", "other", "00:10:00", "00:20:00")               # same time as a, another machine
    others = job_intervals(job_statuses([tmp_path]))
    t = job_times([a, c, d], others)
    assert t["side_by_side"] == 1 and t["jobs"] == 3
    assert t["machines"] == {"2 cores of Test CPU (torch on 1 thread), no GPU (host box)": 1,
                             "2 cores of Test CPU, no GPU (host box)": 1, "2 cores of Test CPU, no GPU (host other)": 1}
    assert "(3 done), 1 beside another job" in times_line(t)
    # machine time: a and b overlap (00:00-01:30 on box), c follows (to 02:00), d runs on another host
    spent = machine_time(others + others[:1])            # a job listed twice (two sections) counts once
    assert spent == {"jobs": 4, "hosts": 2, "summed": (60 + 60 + 30 + 10) * 60.0, "machine": (120 + 10) * 60.0}
    (tmp_path / "restored").mkdir()                      # a restored record: done, times not its own
    (tmp_path / "restored" / "status.json").write_text(json.dumps(
        {"state": "done", "started": "2026-01-01T00:00:00", "finished": "2026-01-01T05:00:00", "restored_from": "x"}))
    statuses = job_statuses([tmp_path])
    assert job_intervals(statuses) == others and untimed_done(statuses) == 1
    assert job_times([a, b], others)["side_by_side"] == 2
    assert job_times([a, b])["side_by_side"] == 0   # nothing to compare against


def test_resumed_jobs_are_named_in_the_provenance(tmp_path):
    # the exact-resume work's status.json field (no kept record has it yet): a list of the resumes
    st = {"state": "done", "seconds": 60.0, "resumes": [{"stage": "policy", "from_step": 2000},
                                                        {"stage": "lam", "from_step": 300}]}
    resumed = SimpleNamespace(path=tmp_path / "job_a", status=st, restored=False, metrics={})
    plain = SimpleNamespace(path=tmp_path / "job_b", status={"state": "done", "seconds": 5.0, "resumes": []},
                            restored=False, metrics={})
    t = job_times([resumed, plain])
    assert t["resumed"] == [("job_a", [("policy", 2000), ("lam", 300)])]
    assert "Resumed from a checkpoint: job_a (policy from step 2000, lam from step 300)." in times_line(t)
    assert "Resumed" not in times_line(job_times([plain]))


def test_unrun_sweep_and_analysis(repo):
    root, _, text = repo
    later = text.split("## Later sweep")[1].split("## Analysis")[0]
    assert "**Not run yet.**" in later and "python train.py -m +sweep=later" in later
    an = text.split("## Analysis")[1]
    assert ["one", "task", "u_t", "32", "0.400", "0.900", "0.500", "40"] in md_rows(an)
    assert "the two measures disagree" in an                 # u wins the silhouette, a the k-NN accuracy
    assert "[smoothness.csv](results/analysis/smoothness.csv)" in an
    smooth = (root / "docs" / "results" / "analysis" / "smoothness.csv").read_text().splitlines()
    assert smooth[0].endswith("jerk ÷ demos,high-band ÷ demos")
    assert "one,policy (uvt target),5,50,1.000,0.100,0.25×,0.50×" in smooth
    assert (root / "docs" / "results" / "analysis" / "one" / "tsne.json").is_file()    # kept next to the page
    assert "Not run yet: `tsne` of two (`python -m uvt.analysis.tsne run_dir=outputs/two`)" in an


def test_regenerating_reads_only_the_files(repo):
    """Same inputs, same page (but for the date line)."""
    root, page, text = repo
    again = build_results("docs/results.yaml", root=root).read_text()
    strip = lambda t: [line for line in t.splitlines() if not line.startswith("Generated by")]  # noqa: E731
    assert strip(again) == strip(text)


SECTION = {"id": "x", "kind": "report", "title": "X", "dirs": ["a"]}
UVT_VS_ACTION = {"claim": "c", "paper": "p", "section": "x", "method": {"target": "uvt"},
                 "baseline": {"target": "action"}}


@pytest.mark.parametrize("bad, match", [
    ({"sections": []}, "non-empty list 'sections'"),
    ({"sections": [{"id": "x", "kind": "plot", "title": "X"}]}, "valid kinds: report, run, analysis"),
    ({"sections": [{"id": "x", "kind": "report", "title": "X"}]}, "needs 'dirs'"),
    ({"sections": [{"id": "x", "kind": "report", "title": "X", "dirs": ["a"], "tables": ["II"]}]}, "valid: I, III"),
    ({"sections": [{"kind": "run", "title": "X", "dir": "a"}]}, "missing key 'id'"),
    ({"sections": [SECTION], "claims": [{"claim": "c", "paper": "p", "section": "y"}]},
     r"claims\[0\]: section 'y' is not a report or analysis section"),
    ({"sections": [SECTION], "claims": [{"claim": "c", "paper": "p", "section": "x"}]},
     r"claims\[0\]: missing key 'method'"),
    ({"sections": [SECTION], "claims": [{**UVT_VS_ACTION, "budget": "soon"}]}, "budget 'soon'"),
    ({"sections": [SECTION], "power": {"section": "x", "difference": 15}}, r"fractions in \(0, 1\)"),
    ({"sections": [SECTION], "power": [{"section": "x", "difference": 0.1}, 0.15]}, r"power\[1\]: expected a mapping"),
    # the structured spec: an unknown key names the valid ones, a wrong type names the key
    ({"sections": [{**SECTION, "tabels": ["I"]}]},
     r"sections\[0\] \(x\): Key 'tabels' not in 'Section'; valid keys: id, kind, title, text"),
    ({"sections": [SECTION], "claims": [{**UVT_VS_ACTION, "measure": "jerk"}]},
     r"claims\[0\]: measure: Invalid value 'jerk', valid: clustering, smoothness"),
])
def test_bad_spec_is_a_clear_error(tmp_path, bad, match):
    p = tmp_path / "results.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ReportError, match=match):
        load_spec(p)


def test_a_claim_whose_method_has_not_run_says_so(repo):
    root, _, _ = repo
    spec = yaml.safe_load((root / "docs" / "results.yaml").read_text())
    spec["claims"] = [{"claim": "UVT beats two-head", "paper": "p", "section": "abl", "method": {"target": "uvt"},
                       "baseline": {"target": "two_head", "lam": "villax_like"}}]
    (root / "docs" / "planned.yaml").write_text(yaml.safe_dump(spec))
    text = build_results("docs/planned.yaml", out=root / "planned.md", root=root).read_text()
    row = next(r for r in md_rows(text.split("## Claims")[1].split("## Statistics")[0]) if r[0] == "UVT beats two-head")
    assert row[2].startswith("not run yet (no run of the section is the baseline ") and row[3:5] == ["—", "—"]
    assert "target=two_head" in row[2] and "lam=villax_like" in row[2]


def test_lam_metrics_of_a_run_are_kept_and_tabled(repo):
    import shutil

    root, _, _ = repo
    run = root / "outputs" / "lamrun"
    run.mkdir(parents=True)
    (run / "metrics.json").write_text(json.dumps({"metrics": {
        "lam/codebook_usage": 1.0, "lam/probe_r2": 0.079, "lam/probe_r2_shuffled": -0.03, "lam/nmi": 0.142,
        "lam/nmi_shuffled": 0.014, "lam/recon_gap": 3.0, "lam/metrics_split": "val", "mvae/val_loss": 1.0}}))
    spec = {"title": "R", "sections": [{"id": "lams", "kind": "analysis", "title": "LAMs", "runs": [
        {"name": "lamrun", "dir": "outputs/lamrun", "do": ["lam"]},
        {"name": "never", "dir": "outputs/never", "do": ["lam"]}]}]}
    (root / "docs" / "lams.yaml").write_text(yaml.safe_dump(spec))

    def table():
        text = build_results("docs/lams.yaml", out=root / "lams.md", root=root).read_text()
        return text, {r[0]: r[1:] for r in md_rows(text.split("## LAMs")[1])}

    text, rows = table()
    assert rows["lamrun"] == ["1.000", "—", "0.079", "-0.030", "0.142", "0.014", "3.000"]
    assert "the LAM metrics of never" in text
    kept = json.loads((root / "results" / "lams" / "lamrun" / "lam.json").read_text())   # next to the page
    assert "metrics_split" not in kept and "mvae/val_loss" not in kept      # scalars of the lam stage only
    shutil.rmtree(run)                                 # outputs/ gone: the kept copy still makes the table
    assert table()[1]["lamrun"] == rows["lamrun"]


def test_a_claim_must_name_one_method(repo):
    root, _, _ = repo
    spec = yaml.safe_load((root / "docs" / "results.yaml").read_text())
    spec["claims"] = [{"claim": "c", "paper": "p", "section": "abl", "method": {"head": "flow_matching"},
                       "baseline": {"target": "action"}}]
    (root / "docs" / "ambiguous.yaml").write_text(yaml.safe_dump(spec))
    with pytest.raises(ReportError, match=r"ambiguous.yaml: claims\[0\]: method \{'head': 'flow_matching'\} matches 2"):
        build_results("docs/ambiguous.yaml", out=root / "other.md", root=root)


def test_cli_names_a_missing_spec(tmp_path):
    res = subprocess.run([sys.executable, "-m", "uvt.report.results", "--spec", str(tmp_path / "nope.yaml")],
                         capture_output=True, text=True, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    assert res.returncode == 2 and "nope.yaml: no such results spec" in res.stderr


def test_the_repositorys_spec_is_valid():
    """Every section of docs/results.yaml says how it is made, and names sweeps that exist."""
    spec = load_spec(ROOT / "docs" / "results.yaml")
    for sec in spec["sections"]:
        assert sec.get("commands"), sec["id"]
        for cmd in sec["commands"]:
            if "+sweep=" in cmd:
                name = cmd.split("+sweep=")[1].split()[0]
                assert (ROOT / "sweeps" / f"{name}.yaml").is_file(), (sec["id"], name)
                assert any(d.endswith(f"sweeps/{name}") for d in sec["dirs"]), (sec["id"], name)


def test_smoothness_groups_are_compared_by_an_exact_permutation_test_over_runs(tmp_path):
    from uvt.report.stats import student_t_interval

    page = Page(tmp_path / "results.md", tmp_path, tmp_path / "results")
    spec = {"title": "An", "smoothness_compare": {"baseline": "action", "against": ["uvt", "two_head"]}}
    rows = lambda jerk: md_rows("\n".join(render_analysis(AnalysisSection(spec, jerk=jerk), page)))  # noqa: E731
    got = {r[0]: r for r in rows({"action": [2.0, 2.2, 1.8, 2.1, 1.9], "uvt": [1.0, 1.1, 0.9, 1.05, 0.95]})}
    m, lo, hi = student_t_interval([1.0, 1.1, 0.9, 1.05, 0.95])
    assert got["uvt"][2] == f"{m:.3f} [{lo:.3f}, {hi:.3f}] (5 runs)" and got["uvt"][4] == "0.50"
    assert got["uvt"][6:] == ["0.01", "**smoother**"]     # every uvt run below every action run: p = 2 / 252
    assert got["two_head"][2] == "no run yet"
    three = rows({"action": [2.0, 2.2, 1.8], "uvt": [1.0, 1.1, 0.9]})[1][7]
    assert three == "not resolved (3 vs 3 runs, p ≥ 0.10)"      # 20 splits cannot reach p < 0.05
    assert rows({"action": [2.0, 2.2], "uvt": [1.0, 1.2]})[1][7] == "not resolved (2 vs 2 runs, p ≥ 0.33)"


def test_out_elsewhere_renders_every_section(repo, tmp_path):
    import shutil

    root, _, text = repo
    copy = tmp_path / "repo"
    shutil.copytree(root, copy)
    shutil.rmtree(copy / "outputs" / "one")          # the analysis outputs are gone: only the kept files remain
    page = build_results("docs/results.yaml", out=tmp_path / "elsewhere" / "page.md", root=copy).read_text()
    an = page.split("## Analysis")[1]
    assert ["one", "task", "u_t", "32", "0.400", "0.900", "0.500", "40"] in md_rows(an)
    assert "`tsne` of one" not in an and (tmp_path / "elsewhere" / "results" / "analysis" / "one").is_dir()
