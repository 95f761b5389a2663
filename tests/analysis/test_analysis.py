"""uvt.analysis: cluster metrics, t-SNE comparison, smoothness measures, run-dir loaders, notebooks."""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass
from pathlib import Path

import nbformat
import numpy as np
import pytest
import torch
from matplotlib.figure import Figure
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

from uvt.analysis import io as aio
from uvt.analysis import smoothness as sm
from uvt.analysis import tsne as ts
from uvt.data.artifacts import save_targets
from uvt.data.hdf5 import DemoWriter

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
TASKS = {"PickCube": "suite_a", "StackCube": "suite_a", "OpenDoor": "suite_b", "OpenDrawer": "suite_b"}
DEMOS, T, K, D, IMG, LATENT = 3, 20, 4, 7, 32, 32


# --- synthetic inputs ---------------------------------------------------------------------------------

def blobs(n_per: int, centers: int, dim: int, spread: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(centers, dim)) * spread
    x = np.concatenate([m + rng.normal(size=(n_per, dim)) for m in means])
    return x, np.repeat([f"c{i}" for i in range(centers)], n_per)


def sine_and_noisy(T_: int = 256, d: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(T_)[:, None]
    clean = np.sin(2 * np.pi * t / 64 + np.arange(d))
    return clean, clean + 0.1 * np.random.default_rng(seed).normal(size=clean.shape)


def write_demos(out: Path) -> dict[str, np.ndarray]:
    """One robomimic file per task; eef_pos[:, 0] carries the step index (read by StampPolicy)."""
    out.mkdir(parents=True)
    actions = {}
    for ti, (task, suite) in enumerate(TASKS.items()):
        w = DemoWriter(out / f"{task}.hdf5", task=task, suite=suite, instruction=f"do the {task}",
                       env_args={"env_name": task})
        for i in range(DEMOS):
            rng = np.random.default_rng(10 * ti + i)
            t = np.arange(T, dtype=np.float32)
            a = (0.3 * np.sin(2 * np.pi * (t[:, None] / T + np.arange(D) / D)) + 0.05 * rng.normal(size=(T, D)))
            obs = {"agentview_image": rng.integers(0, 256, (T, IMG, IMG, 3), dtype=np.uint8),
                   "robot0_eye_in_hand_image": rng.integers(0, 256, (T, IMG, IMG, 3), dtype=np.uint8),
                   "robot0_eef_pos": np.stack([t, np.full(T, ti), np.zeros(T)], 1).astype(np.float32),
                   "robot0_eef_quat": np.tile(np.float32([0, 0, 0, 1]), (T, 1)),
                   "robot0_gripper_qpos": np.zeros((T, 2), np.float32)}
            w.add_demo(i, actions=a.astype(np.float32), states=np.zeros((T, 3)), rewards=np.zeros(T, np.float32),
                       dones=np.zeros(T, np.uint8), obs=obs, model_file="<mujoco/>", seed=i)
            actions[f"{task}/demo_{i}"] = a.astype(np.float32)
        w.finalize(train_fraction=0.67, split_seed=0)
    return actions


def mvae_hparams() -> dict:
    return {"chunk": K, "action_dim": D, "num_tokens": 4, "codebook_size": 16, "latent_dim": LATENT, "hidden": 32}


def write_mvae(out: Path) -> None:
    from uvt.mvae.model import MVAE

    out.mkdir(parents=True)
    torch.manual_seed(0)
    stats = {"q01": [-0.5] * D, "q99": [0.5] * D}
    torch.save({"state_dict": MVAE(**mvae_hparams()).state_dict(), "hparams": {"model": mvae_hparams(),
                "action_stats": stats}}, out / "mvae.pt")


def write_targets(out: Path) -> dict:
    """u_t separated by suite (plus a task offset); rows with t + k past the end are invalid."""
    rng = np.random.default_rng(1)
    suite_centre = {s: rng.normal(size=LATENT) * 4 for s in sorted(set(TASKS.values()))}
    demo, t, u, valid = [], [], [], []
    for ti, (task, suite) in enumerate(TASKS.items()):
        for i in range(DEMOS):
            for s in range(T):
                demo.append(f"{task}/demo_{i}")
                t.append(s)
                ok = s + K <= T
                valid.append(ok)
                u.append(suite_centre[suite] + ti + rng.normal(size=LATENT) if ok else np.zeros(LATENT))
    out.mkdir(parents=True)
    save_targets(out / "targets.npz", np.array(demo), np.array(t), np.array(u, np.float32), np.array(valid))
    return {"demo": np.array(demo), "t": np.array(t), "valid": np.array(valid)}


def write_metrics(run_dir: Path, stages: dict[str, Path]) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "metrics.json").write_text(json.dumps({
        "stages": {n: {"key": f"{n}-0", "path": str(p), "hit": False, "seconds": 0.0} for n, p in stages.items()},
        "metrics": {}}))


@dataclass
class SynthRun:
    dir: Path
    actions: dict[str, np.ndarray]   # what the fixture wrote, for the assertions
    rows: dict[str, np.ndarray]


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> SynthRun:
    """A run directory with demos, mvae and targets stages (no policy stage)."""
    root = tmp_path_factory.mktemp("run")
    cache = root / "cache"
    actions = write_demos(cache / "demos")
    write_mvae(cache / "mvae")
    rows = write_targets(cache / "targets")
    rd = root / "outputs" / "synthetic"
    write_metrics(rd, {"demos": cache / "demos", "mvae": cache / "mvae", "targets": cache / "targets"})
    return SynthRun(rd, actions, rows)


class StampPolicy:
    """Test double: chunk step j predicted at query step t is (100 t + j) in every dimension, with
    t read from proprio[:, 0] (the synthetic demos store the step index there)."""

    def __init__(self, k: int = K, d: int = D):
        self.k, self.d, self.queries, self.resets = k, d, [], 0

    def reset(self):
        self.resets += 1

    def predict_action(self, obs):
        t = np.asarray(obs["proprio"])[:, 0].astype(int)
        assert obs["images"].dtype == np.uint8 and obs["images"].shape[1:] == (2, 3, IMG, IMG)
        assert len(obs["instruction"]) == len(t)
        self.queries += t.tolist()
        stamp = 100.0 * t[:, None] + np.arange(self.k)[None, :]
        return np.repeat(stamp[:, :, None], self.d, axis=2).astype(np.float32)


# --- cluster metrics ----------------------------------------------------------------------------------

def test_separated_clusters_score_high_and_mixed_ones_low():
    sep_x, y = blobs(40, 3, 6, spread=12.0)
    mixed_x = np.random.default_rng(1).normal(size=sep_x.shape)
    sep, mixed = ts.cluster_metrics(sep_x, y), ts.cluster_metrics(mixed_x, y)
    assert sep["silhouette"] > 0.6 and sep["knn_accuracy"] > 0.95
    assert abs(mixed["silhouette"]) < 0.1 and mixed["knn_accuracy"] < 0.55
    assert sep["knn_chance"] == pytest.approx(1 / 3) and sep["classes"] == 3


def test_grouped_knn_holds_out_whole_trajectories():
    # Each "demo" is a tight clump at a random place; its label is random. With random folds a test
    # point's neighbours are its own demo's steps (perfect score); holding out demos leaves chance.
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(24, 4)) * 10
    x = np.repeat(centres, 10, axis=0) + 0.01 * rng.normal(size=(240, 4))
    demo = np.repeat(np.arange(24), 10)
    y = np.repeat(np.tile(["a", "b"], 12), 10)
    leaky = ts.cluster_metrics(x, y, k=3)
    grouped = ts.cluster_metrics(x, y, groups=demo, k=3)
    assert leaky["knn_accuracy"] > 0.99
    assert grouped["knn_grouped"] and grouped["knn_accuracy"] < 0.8


def test_metrics_undefined_for_one_class_are_nan():
    m = ts.cluster_metrics(np.random.default_rng(0).normal(size=(20, 3)), np.array(["x"] * 20))
    assert np.isnan(m["silhouette"]) and np.isnan(m["knn_accuracy"]) and m["knn_chance"] == 1.0
    with pytest.raises(ValueError, match="labels"):
        ts.cluster_metrics(np.zeros((5, 2)), np.zeros(4))


def test_subsample_is_seeded_stratified_and_bounded():
    labels = {"task": np.repeat(["a", "b", "c", "d"], [400, 300, 200, 100])}
    i1, i2 = ts.subsample(labels, 100, seed=3), ts.subsample(labels, 100, seed=3)
    np.testing.assert_array_equal(i1, i2)
    assert len(i1) == 100 and len(np.unique(i1)) == 100 and np.all(np.diff(i1) > 0)
    _, counts = np.unique(labels["task"][i1], return_counts=True)
    np.testing.assert_array_equal(counts, [40, 30, 20, 10])
    assert not np.array_equal(i1, ts.subsample(labels, 100, seed=4))
    np.testing.assert_array_equal(ts.subsample(labels, 5000, seed=0), np.arange(1000))


def test_embed_tsne_is_deterministic_and_two_dimensional():
    x, _ = blobs(15, 3, 5, spread=8.0)
    e1, e2 = ts.embed_tsne(x, seed=0), ts.embed_tsne(x, seed=0)
    assert e1.shape == (45, 2) and np.isfinite(e1).all()
    np.testing.assert_allclose(e1, e2)


def test_compare_spaces_scores_both_spaces_on_the_same_samples_and_plots():
    # u separates suites, a (unrelated noise, other width) does not; demo ids group the k-NN folds.
    rng = np.random.default_rng(0)
    suite = np.repeat(["s0", "s1"], 60)
    task = np.repeat(["t0", "t1", "t2", "t3"], 30)
    demo = np.repeat(np.arange(12), 10)
    u = rng.normal(size=(120, 8)) + np.where(suite == "s0", 5.0, -5.0)[:, None]
    a = rng.normal(size=(120, 28))
    res = ts.compare_spaces(u, a, {"task": task, "suite": suite, "demo": demo}, seed=0, max_points=80, perplexity=10)
    m = res["metrics"]
    assert m["n_points"] == 80 and m["n_total"] == 120 and len(res["index"]) == 80
    assert set(m["spaces"]) == {"u", "a"} and set(m["spaces"]["u"]["original"]) == {"task", "suite"}
    assert m["spaces"]["u"]["dim"] == 8 and m["spaces"]["a"]["dim"] == 28
    su, sa = m["spaces"]["u"]["original"]["suite"], m["spaces"]["a"]["original"]["suite"]
    assert su["silhouette"] > sa["silhouette"] + 0.3 and su["knn_accuracy"] > sa["knn_accuracy"] + 0.3
    assert su["knn_grouped"]
    np.testing.assert_array_equal(res["labels"]["suite"], suite[res["index"]])
    assert res["embedding"]["u"].shape == (80, 2) and "tsne" in m["spaces"]["a"]
    json.dumps(m)  # the metrics are plain JSON
    fig = ts.plot_tsne(res)
    assert isinstance(fig, Figure) and len(fig.axes) == 4
    with pytest.raises(ValueError, match="labels\\['task'\\]"):
        ts.compare_spaces(u, a, {"task": task[:10]})
    # a one-suite run (LIBERO-Spatial alone): its suite label has one class and is not scored or drawn
    one = ts.compare_spaces(u, a, {"task": task, "suite": np.repeat("s0", 120), "demo": demo}, seed=0,
                            max_points=80, perplexity=10)
    assert set(one["metrics"]["spaces"]["u"]["original"]) == {"task"} and len(ts.plot_tsne(one).axes) == 2
    with pytest.raises(ValueError, match="no label to score"):
        ts.compare_spaces(u, a, {"demo": demo}, embed=False)


# --- smoothness ---------------------------------------------------------------------------------------

def test_noise_adds_jerk_and_high_band_energy():
    clean, noisy = sine_and_noisy()
    assert np.all(sm.mean_squared_jerk(noisy) > 100 * sm.mean_squared_jerk(clean))
    hf_clean, hf_noisy = sm.high_freq_energy_fraction(clean), sm.high_freq_energy_fraction(noisy)
    assert np.all(hf_clean < 1e-3) and np.all(hf_noisy > 0.01)
    assert sm.mean_squared_jerk(noisy, per_dim=False) == pytest.approx(float(np.mean(sm.mean_squared_jerk(noisy))))


def test_jerk_is_scale_free_when_normalised_and_dt_scaled():
    _, noisy = sine_and_noisy()
    np.testing.assert_allclose(sm.mean_squared_jerk(10 * noisy), sm.mean_squared_jerk(noisy), rtol=1e-9)
    np.testing.assert_allclose(sm.mean_squared_jerk(10 * noisy, normalize=False),
                               100 * sm.mean_squared_jerk(noisy, normalize=False), rtol=1e-9)
    np.testing.assert_allclose(sm.mean_squared_jerk(noisy, dt=0.5), 64 * sm.mean_squared_jerk(noisy), rtol=1e-9)


def test_high_band_fraction_follows_the_frequency():
    t = np.arange(200)[:, None]
    slow, fast = np.sin(2 * np.pi * 0.02 * t), np.sin(2 * np.pi * 0.4 * t)  # 0.04 and 0.8 of Nyquist
    assert sm.high_freq_energy_fraction(slow)[0] < 0.01 and sm.high_freq_energy_fraction(fast)[0] > 0.99
    assert sm.high_freq_energy_fraction(fast, cutoff=0.9)[0] < 0.01
    with pytest.raises(ValueError, match="cutoff"):
        sm.high_freq_energy_fraction(slow, cutoff=1.5)


def test_batches_lists_and_constant_dims():
    clean, noisy = sine_and_noisy()
    batch = np.stack([clean, noisy])
    np.testing.assert_allclose(sm.mean_squared_jerk(batch), sm.mean_squared_jerk([clean, noisy]))
    np.testing.assert_allclose(sm.mean_squared_jerk(batch),
                               (sm.mean_squared_jerk(clean) + sm.mean_squared_jerk(noisy)) / 2)
    with_const = np.concatenate([noisy, np.ones((len(noisy), 1))], axis=1)
    per_dim = sm.mean_squared_jerk(with_const)
    assert np.isnan(per_dim[-1]) and np.isfinite(per_dim[:-1]).all()
    assert sm.mean_squared_jerk(with_const, per_dim=False) == pytest.approx(float(np.mean(per_dim[:-1])))
    assert np.isnan(sm.high_freq_energy_fraction(with_const)[-1])
    with pytest.raises(ValueError, match="T >= 4"):
        sm.mean_squared_jerk(np.zeros((3, 2)))


def test_smoothness_table_and_trajectory_plot():
    clean, noisy = sine_and_noisy(T_=64, d=7)
    table = sm.smoothness_table({"smooth": [clean], "noisy": np.stack([noisy, noisy])})
    assert (table["noisy"]["msj"] > table["smooth"]["msj"]
            and table["noisy"]["hf_fraction"] > table["smooth"]["hf_fraction"])
    assert table["noisy"]["trajectories"] == 2 and table["noisy"]["steps"] == 128
    assert len(table["smooth"]["msj_per_dim"]) == 7
    json.dumps(table)
    assert "| noisy | 2 | 128 |" in sm.format_table(table)
    fig = sm.plot_trajectories({"smooth": clean, "noisy": noisy}, dims=[0, 3, 6])
    assert isinstance(fig, Figure) and sum(ax.get_visible() for ax in fig.axes) == 3
    assert len(fig.axes[0].lines) == 2
    with pytest.raises(ValueError, match="dims"):
        sm.plot_trajectories({"smooth": clean}, dims=[7])


# --- run directory loaders ----------------------------------------------------------------------------

def test_targets_join_their_action_chunks_and_labels(run):
    u, a_flat, labels = aio.load_targets_with_actions(run.dir)   # k from the MVAE artifact
    rows = run.rows
    n_valid = int(rows["valid"].sum())
    assert u.shape == (n_valid, LATENT) and a_flat.shape == (n_valid, K * D)
    demo, t = rows["demo"][rows["valid"]], rows["t"][rows["valid"]]
    np.testing.assert_array_equal(labels["demo"], demo)
    for i in (0, 7, n_valid - 1):
        acts = run.actions[demo[i]]
        np.testing.assert_array_equal(a_flat[i].reshape(K, D), acts[t[i]:t[i] + K])
        task = demo[i].split("/")[0]
        assert labels["task"][i] == task and labels["suite"][i] == TASKS[task]


def test_chunk_past_the_end_repeats_the_last_action(run):
    k = T   # longer than any valid row leaves inside the episode
    _, a_flat, labels = aio.load_targets_with_actions(run.dir, chunk=k)
    i = int(np.flatnonzero(labels["demo"] == "OpenDoor/demo_1")[-1])   # last valid t = T - K
    chunk = a_flat[i].reshape(k, D)
    acts = run.actions["OpenDoor/demo_1"]
    np.testing.assert_array_equal(chunk[:K], acts[T - K:])
    np.testing.assert_array_equal(chunk[K:], np.repeat(acts[-1:], k - K, axis=0))
    np.testing.assert_array_equal(aio.action_chunks(acts, np.array([T - 1]), 3)[0], np.repeat(acts[-1:], 3, 0))


def test_missing_stages_and_files_are_named(run, tmp_path):
    with pytest.raises(aio.RunDirError, match="metrics.json.*train.py"):
        aio.load_targets_with_actions(tmp_path)
    rd = tmp_path / "no_targets"
    write_metrics(rd, {"demos": Path(aio.stage_path(run.dir, "demos"))})
    with pytest.raises(aio.RunDirError, match="stage 'targets' missing.*run_until=targets"):
        aio.load_targets_with_actions(rd, chunk=K)
    with pytest.raises(aio.RunDirError, match="stage 'mvae' missing"):
        aio.chunk_length(rd)
    with pytest.raises(aio.RunDirError, match="stage 'policy' missing.*run_until=policy"):
        aio.policy_vs_demo_series(run.dir, 2)
    gone = tmp_path / "gone"
    write_metrics(gone, {"targets": tmp_path / "deleted"})
    with pytest.raises(aio.RunDirError, match="no longer exists"):
        aio.load_targets_with_actions(gone, chunk=K)
    empty = tmp_path / "empty_policy"
    empty.mkdir()
    write_metrics(tmp_path / "p", {"policy": empty})
    with pytest.raises(aio.RunDirError, match="policy.ckpt"):
        aio.policy_checkpoint(tmp_path / "p")
    # targets naming a task the demos stage lacks
    only_pick = tmp_path / "demos_subset"
    only_pick.mkdir()
    (only_pick / "PickCube.hdf5").symlink_to(Path(aio.stage_path(run.dir, "demos")) / "PickCube.hdf5")
    rd2 = tmp_path / "subset"
    write_metrics(rd2, {"demos": only_pick, "targets": Path(aio.stage_path(run.dir, "targets"))})
    with pytest.raises(aio.RunDirError, match="no file for task 'OpenDoor'"):
        aio.load_targets_with_actions(rd2, chunk=K)


def test_ensure_run_dir_produces_once_or_fails_clearly(tmp_path):
    rd = tmp_path / "made"
    with pytest.raises(aio.RunDirError, match="train.py"):
        aio.ensure_run_dir(rd)
    with pytest.raises(aio.RunDirError, match="exit code 3"):
        aio.ensure_run_dir(rd, produce=["-c", "raise SystemExit(3)"], cwd=tmp_path)
    with pytest.raises(aio.RunDirError, match="wrote no"):
        aio.ensure_run_dir(rd, produce=["-c", "pass"], cwd=tmp_path)
    write = f"import pathlib; p = pathlib.Path({str(rd)!r}); p.mkdir(); (p / 'metrics.json').write_text('{{}}')"
    assert aio.ensure_run_dir(rd, produce=["-c", write], cwd=tmp_path) == rd.resolve()
    assert aio.ensure_run_dir(rd, produce=["-c", "raise SystemExit(1)"]) == rd.resolve()  # present: not re-run
    assert aio.SMOKE_COMMAND == ("train.py", "+experiment=smoke")


def test_pick_demos_round_robins_tasks_from_the_held_out_split(run):
    files = aio.open_demos(run.dir)
    try:
        picked = aio.pick_demos(files, 6)
        valid = {f"{t}/{d}" for t, f in files.items() for d in f.split("valid")}
        all_names = aio.pick_demos(files, 100, split=None)
    finally:
        aio._close(files)
    assert len(valid) == len(TASKS)                     # the fixture holds out one demo per task
    assert len(picked) == 6 and set(picked[:4]) == valid  # held-out ones first, one per task ...
    assert not set(picked[4:]) & valid and picked[4].split("/")[0] != picked[5].split("/")[0]  # ... then the rest
    assert len(all_names) == len(TASKS) * DEMOS and all_names[:4] == [f"{t}/demo_0" for t in sorted(TASKS)]


@pytest.mark.parametrize("n", [None, 1, 3])
def test_policy_series_stitches_the_first_n_steps_of_each_chunk(run, n):
    pol = StampPolicy()
    res = aio.policy_vs_demo_series(run.dir, 2, n, policy=pol, split=None)
    step = K if n is None else n
    assert res.execute_steps == step and res.chunk == K and res.target == "StampPolicy"
    assert res.demos == ["OpenDoor/demo_0", "OpenDrawer/demo_0"] and pol.resets == 2
    s = np.arange(T)
    expect = 100.0 * (s // step * step) + s % step           # query step * 100 + offset inside the chunk
    for p, d, key in zip(res.policy, res.demo, res.demos):
        assert p.shape == d.shape == (T, D)
        np.testing.assert_array_equal(p[:, 0], expect)
        np.testing.assert_array_equal(d, run.actions[key])
    assert pol.queries == list(range(0, T, step)) * 2
    assert list(res.series()) == ["policy (StampPolicy target)", "demonstration"]
    with pytest.raises(ValueError, match="execute_steps"):
        aio.policy_vs_demo_series(run.dir, 1, K + 1, policy=StampPolicy())


# --- commands -----------------------------------------------------------------------------------------

def test_tsne_command_writes_figure_and_numbers(run):
    metrics = ts.main([f"run_dir={run.dir}", "max_points=120", "seed=0", "perplexity=10"])
    out = run.dir / "analysis"
    saved = json.loads((out / "tsne.json").read_text())
    assert (out / "tsne.png").stat().st_size > 0 and saved["n_points"] == 120
    assert (saved["spaces"]["u"]["original"]["suite"]["silhouette"]
            == metrics["spaces"]["u"]["original"]["suite"]["silhouette"])
    # the synthetic u_t separates suites, the synthetic actions do not
    assert (saved["spaces"]["u"]["original"]["suite"]["knn_accuracy"]
            > saved["spaces"]["a"]["original"]["suite"]["knn_accuracy"])
    with pytest.raises(SystemExit, match="unknown argument"):
        ts.main([f"run_dir={run.dir}", "bogus=1"])


def test_smoothness_command_writes_figure_and_table(run):
    summary = sm.run(run.dir, demos=2, execute_steps=2, policy=StampPolicy())
    saved = json.loads((run.dir / "analysis" / "smoothness.json").read_text())
    assert (run.dir / "analysis" / "smoothness.png").stat().st_size > 0
    assert saved["execute_steps"] == 2 and saved["chunk"] == K and set(saved["table"]) == set(summary["table"])
    assert saved["table"]["demonstration"]["trajectories"] == 2
    with pytest.raises(SystemExit, match="stage 'policy' missing"):   # the command without a policy stage
        sm.main([f"run_dir={run.dir}"])


# --- notebooks ----------------------------------------------------------------------------------------

def execute(name: str, run_dir: Path, monkeypatch, nb: nbformat.NotebookNode | None = None,
            **params) -> nbformat.NotebookNode:
    """Run a notebook headless against ``run_dir`` (via UVT_RUN_DIR, read by its parameters cell);
    ``params`` go into a cell after the parameters cell, as papermill injects them. ``nb`` (if given)
    is filled in place, also when a cell fails."""
    monkeypatch.setenv("UVT_RUN_DIR", str(run_dir))
    nb = nb if nb is not None else nbformat.read(NOTEBOOKS / name, as_version=4)
    if params:
        at = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
        nb.cells.insert(at + 1, nbformat.v4.new_code_cell("\n".join(f"{k} = {v!r}" for k, v in params.items())))
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return nb


def images(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


@pytest.mark.parametrize("name", ["tsne.ipynb", "smoothness.ipynb"])
def test_notebooks_are_stored_without_outputs_and_name_their_parameters(name):
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.outputs == [] and c.execution_count is None for c in code)
    params = [c for c in code if "parameters" in c.metadata.get("tags", [])]
    assert len(params) == 1 and 'os.environ.get("UVT_RUN_DIR", "outputs/smoke")' in params[0].source


def test_tsne_notebook_executes_on_a_run_dir(run, monkeypatch):
    nb = execute("tsne.ipynb", run.dir, monkeypatch, MAX_POINTS=120, PERPLEXITY=10.0, CHUNK=K)
    assert images(nb) == 1
    text = "".join(o.get("data", {}).get("text/markdown", "") for c in nb.cells if c.cell_type == "code"
                   for o in c.outputs)
    assert "| u_t | suite |" in text and "| a_t | task |" in text


def test_smoothness_notebook_runs_the_demo_part_and_requires_a_policy_stage(run, monkeypatch):
    nb = nbformat.read(NOTEBOOKS / "smoothness.ipynb", as_version=4)
    with pytest.raises(CellExecutionError, match="stage 'policy' missing"):
        execute("smoothness.ipynb", run.dir, monkeypatch, nb)
    assert images(nb) == 1                              # the demonstration panels ran before the policy part
    assert any("| demonstration |" in o.get("data", {}).get("text/markdown", "")
               for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def write_policy(out: Path, run_dir: Path) -> Path:
    """An untrained micro UVT policy (tiny_qwen at test width), saved as a VLAModule checkpoint."""
    from helpers import save_policy_ckpt, tiny_policy
    from uvt.mvae.artifact import load_artifact

    art = load_artifact(aio.stage_path(run_dir, "mvae"))
    m = tiny_policy("uvt", image_size=IMG, action_stats=art.action_stats,
                    proprio_stats={"q01": [-1.0] * 9, "q99": [20.0] * 9}, chunk=K, action_dim=D, proprio_dim=9,
                    num_views=2, instructions=[f"do the {t}" for t in TASKS], mvae_artifact=art)
    out.mkdir(parents=True)
    save_policy_ckpt(m, out / "policy.ckpt")
    return out


@pytest.mark.slow   # imports Lightning and transformers, builds a policy
def test_smoothness_notebook_with_a_policy_checkpoint(run, tmp_path, monkeypatch):
    # Checked here, not at collection: importing uvt.policy pulls in Lightning.
    if not hasattr(importlib.import_module("uvt.policy"), "load_policy"):
        pytest.skip("uvt.policy.load_policy does not exist yet")
    stages = {n: aio.stage_path(run.dir, n) for n in ("demos", "mvae", "targets")}
    stages["policy"] = write_policy(tmp_path / "policy", run.dir)
    rd = tmp_path / "with_policy"
    write_metrics(rd, stages)
    res = aio.policy_vs_demo_series(rd, 2, 2)
    assert res.target == "uvt" and res.chunk == K and res.policy[0].shape == (T, D)
    assert list(res.series())[0] == "decoded from û_t"
    nb = execute("smoothness.ipynb", rd, monkeypatch)
    assert images(nb) == 2
