"""A fake sweep made of the files a real run writes, by the writers that write them: the composed config
(Hydra's compose API, saved as Hydra saves `.hydra/config.yaml`), the overrides list, and the evaluation
tables (`uvt.eval.metrics.EvalResults.write`, as RolloutEvalCallback calls it). Shared by tests/report/."""

import json
from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from uvt.eval.metrics import EpisodeRecord, EvalResults

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"
SUITE = "single_arm"
TASKS = ["Lift", "Stack"]
BASE = ["+experiment=smoke", "run_name=abl", "data.tasks=[Lift,Stack]", "eval.every_steps=[4]"]

# (trials, full, half) per task, per (target, seed, step): every success rate is read back from these
COUNTS = {
    ("action", 0, 4): {"Lift": (10, 2, 2), "Stack": (10, 0, 2)},
    ("action", 1, 4): {"Lift": (10, 4, 0), "Stack": (10, 1, 2)},
    ("action", 0, 8): {"Lift": (10, 6, 2), "Stack": (10, 3, 0)},
    ("action", 1, 8): {"Lift": (10, 8, 0), "Stack": (10, 5, 2)},
    ("uvt", 0, 4): {"Lift": (10, 5, 0), "Stack": (10, 2, 2)},
    ("uvt", 1, 4): {"Lift": (10, 7, 2), "Stack": (10, 4, 0)},
    ("uvt", 0, 8): {"Lift": (10, 9, 0), "Stack": (10, 6, 0)},
    ("uvt", 1, 8): {"Lift": (10, 9, 1), "Stack": (10, 8, 0)},
    ("two_head", 0, 4): {"Lift": (10, 3, 1), "Stack": (10, 1, 1)},
}


def md_rows(text):
    """The cells of every Markdown table row in ``text`` (separator lines left out), stripped."""
    rows = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in text.splitlines() if ln.startswith("|")]
    return [r for r in rows if not all(set(c) <= set(":-") for c in r)]


def _compose(overrides, hydra=False):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose("train", overrides=list(overrides), return_hydra_config=hydra)


def _episodes(counts, perturbation="none"):
    eps = []
    for task, (n, full, half) in counts.items():
        for i in range(n):
            ok, h = i < full, full <= i < full + half
            eps.append(EpisodeRecord(task=task, suite=SUITE, index=i, seed=1000 + i, success=ok, half_success=h,
                                     steps=10, reason="success" if ok else "timeout", perturbation=perturbation))
    return eps


def _score(counts):
    n = sum(c[0] for c in counts.values())
    return (sum(c[1] for c in counts.values()) + 0.5 * sum(c[2] for c in counts.values())) / n


def _job(root, dirname, job_overrides, evals, state="done", perturbations=None):
    """A job directory as train.py leaves it: .hydra/{config,overrides}.yaml, eval/results_<step>.*,
    metrics.json when finished, status.json."""
    overrides = [*BASE, *job_overrides]
    d = root / dirname
    (d / ".hydra").mkdir(parents=True)
    OmegaConf.save(_compose(overrides), d / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), d / ".hydra" / "overrides.yaml")
    history = {}
    for step, counts in evals.items():
        eps = _episodes(counts)
        for p in perturbations or []:
            eps += _episodes(counts if p != "camera" else {t: (n, 0, f) for t, (n, f, _h) in counts.items()}, p)
        res = EvalResults(eps)
        res.write(d / "eval", f"results_{step}")
        history[str(step)] = res.mean_success("none")
    if state == "done":
        (d / "metrics.json").write_text(json.dumps({"run_name": "abl", "seed": int(job_overrides[0].split("=")[1]),
                                                    "stages": {}, "metrics": {"policy/steps": 8,
                                                                              "policy/eval_history": history}}))
    (d / "status.json").write_text(json.dumps({"state": state, **({"error": "RuntimeError: boom"}
                                                                  if state == "failed" else {})}))
    return d
