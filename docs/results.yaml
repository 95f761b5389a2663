# The claims table, the power calculation and the sections of docs/results.md. Regenerate the page with
#   python -m uvt.report.results
# (docs/report.md, "The results page"). Text here is prose: every number on the page is read from the
# runs' files (metrics.json, status.json, eval/results_<step>.csv, analysis/*.json), but for the paper's
# numbers the claims quote. Paths are relative to the repository root; each report section writes its
# full report under docs/results/<id>/.
title: Results
out: docs/results.md
files_dir: results
# Every report section reads its runs from their records (uvt.report.records): the page first copies
# the runs' small files (config, status, metrics, evaluation tables) from outputs/ to records.dir, so it
# can be made again when outputs/ is gone (a new machine).
records: {dir: docs/results/runs, outputs: outputs}
# The smallest difference in success that matters here (the power calculation below is sized for it; the
# paper's early gains are 8-16 points): an unresolved comparison says whether its interval rules it out.
margin: 0.15
# Why the robosuite sections' suite cells pool fewer tasks than their runs train on (the page counts them).
eval_tasks_note: "chosen from the baseline's calibration run (the Calibration section)"
text: >-
  The paper's experiments at a 2-core CPU's scale: tiny models of the real architectures, trained from scratch
  on scripted demonstrations, on LIBERO's libero_spatial scenes (its protocol, lite render) and our robosuite
  tasks; not comparable with published LIBERO numbers.

# The claims table that opens the page: which section, comparison and cell answers each claim of the paper
# (uvt.report.results.claims). `paper` is the only typed number on the page: quoted from the paper, with its
# source. A section on new data (LIBERO scenes) plugs in by adding its section and its claims here.
claims:
  - claim: UVT vs action, first
    paper: "95.0 vs 78.8 (+16.2), Spatial, 10k (Tab. I, III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, last
    paper: "98.6 vs 96.2 (+2.4), Spatial, 100k (Tab. I)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: UVT vs two-head UniVLA-like, first
    paper: "95.0 vs 86.4 (+8.6), Spatial, 10k (Tab. III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: two_head, lam: univla_like}
    budget: early
  - claim: UVT vs two-head Villa-X-like, first
    paper: "95.0 vs 83.2 (+11.8), Spatial, 10k (Tab. III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: two_head, lam: villax_like}
    budget: early
  - claim: release's loss vs the paper's, first
    paper: "trains with L2 + 0.5 L1 (Sec. IV-A); no number"
    section: libero_loss
    method: {target.align_loss: l1}
    baseline: {target.align_loss: "null"}
    budget: early
  - claim: release's loss vs the paper's, last
    paper: "no number"
    section: libero_loss
    method: {target.align_loss: l1}
    baseline: {target.align_loss: "null"}
    budget: late
  - claim: UVT vs action, flow head, first
    paper: "no number; faster convergence on both VLAs (Sec. I)"
    section: libero_heads
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, flow head, last
    paper: "98.4 vs 98.4 (+0.0), pi0.5, Spatial (Tab. II)"
    section: libero_heads
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: u_t groups tasks more than a_t
    paper: "t-SNE figure, no number (Sec. IV-F)"
    section: libero_analysis
    measure: clustering
    label: task
  - claim: UVT's actions smoother than action's
    paper: "figure, no number (Sec. IV-D, IV-F)"
    section: libero_analysis
    measure: smoothness
    method: uvt
    baseline: action
  - claim: UVT vs action, first
    paper: "95.0 vs 78.8 (+16.2), Spatial, 10k (Tab. I, III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, last
    paper: "98.6 vs 96.2 (+2.4), Spatial, 100k (Tab. I)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: UVT vs two-head UniVLA-like, first
    paper: "95.0 vs 86.4 (+8.6), Spatial, 10k (Tab. III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: two_head, lam: univla_like}
    budget: early
  - claim: UVT vs two-head Villa-X-like, first
    paper: "95.0 vs 83.2 (+11.8), Spatial, 10k (Tab. III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: two_head, lam: villax_like}
    budget: early
  - claim: UVT vs action, flow head, last
    paper: "96.9 vs 96.2 (+0.7), pi0.5, LIBERO avg. (Tab. II)"
    section: table_i
    method: {target: uvt, head: flow_matching}
    baseline: {target: action, head: flow_matching}
    budget: late
  # The perturbed claim (paper: 81.5 vs 34.0 on LIBERO-Plus Spatial at 10k) is left out until the
  # step_budget sweep is run again: its perturbed episodes were rendered with the wrong GL context (see
  # that section's text), so they cannot answer it.
  - claim: UVT vs action, two arms, last
    paper: "54 vs 38 (+16) %, real Lift Pot (Sec. IV-D)"
    section: bimanual
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: u_t groups tasks more than a_t
    paper: "t-SNE figure, no number (Sec. IV-F)"
    section: analysis
    measure: clustering
    label: task
  - claim: UVT's actions smoother than action's
    paper: "figure, no number (Sec. IV-D, IV-F)"
    section: analysis
    measure: smoothness
    method: uvt
    baseline: action
  - claim: release's loss vs the paper's, first
    paper: "trains with L2 + 0.5 L1 (Sec. IV-A); no number"
    section: uvt_loss
    method: {variant: uvt_l1_release}
    baseline: {variant: uvt}
    budget: early
  - claim: release's loss vs the paper's, last
    paper: "no number"
    section: uvt_loss
    method: {variant: uvt_l1_release}
    baseline: {variant: uvt}
    budget: late

# Power before compute (uvt.report.power): the seed-to-seed and trial-to-trial variances measured on a
# section's runs at a budget, and the seeds x trials per task that resolve `difference` (default: `margin`)
# with `power`; one entry per section measured (LIBERO's main claim first).
power:
  - section: libero_spatial
    budget: early
    power: 0.8
    seeds: [2, 3, 4, 6, 8, 10]
    trials_per_task: [10, 20, 50]
    # the LIBERO paper-regime runs: a baseline in the band, seeds x trials to resolve 10 and 15 points
    baseline: [0.3, 0.6]
    differences: [0.10, 0.15]

sections:
  - id: default_run
    kind: run
    title: Default run
    dir: docs/results/default_run
    commands:
      - python train.py +experiment=uvt_pi05
    text: >-
      The README's main command with an empty cache (Lift and Door, 50 demos each, UVT on the flow head, 20
      trials per task), run with num_threads=1 beside two other jobs: a smoke-scale default, not a benchmark
      number.

  - id: libero_spatial
    kind: report
    title: "LIBERO-Spatial scenes: action, two-head and UVT, regression head (the main claim, Table III)"
    dirs: [outputs/libero_vla_adapter_s0, outputs/libero_vla_adapter_s1, outputs/libero_uvt_vla_adapter,
           outputs/libero_uvt_vla_adapter_s1, outputs/libero_two_head_univla_vla_adapter,
           outputs/libero_two_head_univla_vla_adapter_s1, outputs/libero_two_head_villax_vla_adapter,
           outputs/libero_two_head_villax_vla_adapter_s1, outputs/libero_uvt_vla_adapter_s2,
           outputs/libero_two_head_univla_vla_adapter_s2]
    tables: [III, I]
    outcomes: csv
    compare:
      baseline: {target: action}
      against: [{target: uvt}, {target: two_head}]
      tasks: ["(suite)"]
    commands:
      - >-
        for s in 0 1; do python train.py +experiment=vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_vla_adapter_s$s seed=$s policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1; done
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_uvt_vla_adapter seed=0 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_uvt_vla_adapter_s1 seed=1 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=two_head_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_two_head_univla_vla_adapter seed=0 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=two_head_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_two_head_univla_vla_adapter_s1 seed=1 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_uvt_vla_adapter_s2 seed=2 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=two_head_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_two_head_univla_vla_adapter_s2 seed=2 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=two_head_vla_adapter lam=villax_like data=libero_spatial benchmark=libero
        run_name=libero_two_head_villax_vla_adapter seed=0 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=two_head_vla_adapter lam=villax_like data=libero_spatial benchmark=libero
        run_name=libero_two_head_villax_vla_adapter_s1 seed=1 policy.max_steps=4000 'eval.every_steps=[2000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
    text: >-
      The main claim and Table III on libero_spatial (LIBERO's protocol): the VLA-Adapter-like policy (tiny
      Qwen2, regression head) from scratch on 30 scripted demos per task (64 px, lite) on a_t, a_t plus a LAM-
      code head (two-head), or u_t (one LAM and MVAE), 10 trials per task. The baseline sits at the floor: it
      asks whether UVT lifts the policy off it sooner. A few out-of-memory worker kills count as failures. The
      third seeds of UVT and the UniVLA-like two-head came after a look (exploratory).
    design: {seeds: [0, 1], episodes_per_task: 10, budgets: [2000, 4000]}

  - id: libero_loss
    kind: report
    title: "LIBERO-Spatial scenes: the paper's loss vs the release's"
    dirs: [outputs/libero_uvt_vla_adapter, outputs/libero_uvt_vla_adapter_s1, outputs/libero_uvt_vla_adapter_s2,
           outputs/libero_uvt_l1_release_vla_adapter, outputs/libero_uvt_l1_release_vla_adapter_s1]
    tables: [III]
    commands:
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_uvt_l1_release_vla_adapter seed=0 target.align_loss=l1 target.decode_weight=1.0
        policy.max_steps=4000 'eval.every_steps=[2000]' benchmark.early_steps=1000 num_threads=1 eval.workers=1
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_uvt_l1_release_vla_adapter_s1 seed=1 target.align_loss=l1 target.decode_weight=1.0
        policy.max_steps=4000 'eval.every_steps=[2000]' benchmark.early_steps=1000 num_threads=1 eval.workers=1
    design: {seeds: [0, 1], episodes_per_task: 10, budgets: [2000, 4000]}
    compare:
      baseline: {target.align_loss: "null"}
      against: [{target.align_loss: l1}]
      tasks: ["(suite)"]
    text: >-
      The UVT policy above with the release's loss (target.align_loss=l1 target.decode_weight=1.0) against the
      paper's (L2, decode weight 0.5), same demos, LAM, MVAE and schedule. The release's seed 1 resumed from
      its checkpoint after its early evaluation.

  - id: libero_heads
    kind: report
    title: "LIBERO-Spatial scenes: the flow-matching head (Table I's other head)"
    dirs: [outputs/sweeps/libero_heads]
    tables: [III]
    design: {seeds: [0, 1, 2], episodes_per_task: 10, budgets: [2000, 4000]}
    compare:
      baseline: {target: action}
      against: [{target: uvt}]
      tasks: ["(suite)"]
    commands:
      - python train.py -m +sweep=libero_heads num_threads=1 eval.workers=1
    text: >-
      Table I's pi0.5-like policy (tiny PaliGemma, flow-matching head) on the action chunk and on u_t,
      same demos, LAM, MVAE, schedule and evaluation as the regression-head section above.

  - id: flow_screen
    kind: report
    title: "The flow head's screen: UVT with one change at a time (flow_screen)"
    dirs: [outputs/sweeps/flow_screen]
    tables: []
    design: {seeds: [0, 1], episodes_per_task: 20, budgets: [2000, 4000]}
    compare:
      baseline: {variant: action}
      against: [{variant: uvt}, {variant: uvt_flow_std}, {variant: uvt_flow_tokens8}, {variant: uvt_flow_decode_low_t}]
      tasks: ["(suite)"]
    commands:
      - for s in 0 1; do python train.py -m +sweep=flow_screen seed=$s num_threads=1; done
      - python -m uvt.analysis.flow_screen dirs=outputs/sweeps/flow_screen measure=true
    text: >-
      The main job's data (Lift, Door; tiny PaliGemma, flow head): the action baseline against UVT's default
      and UVT with one change each, designed before the runs (sweeps/flow_screen.yaml; per-seed and offline
      numbers: docs/policy.md).

  - id: libero_calibration
    kind: report
    title: "LIBERO calibration: the action baseline on LIBERO-Spatial at 1000, 2000 and 4000 steps"
    dirs: [outputs/libero_calib_vla_adapter]
    tables: [I]
    commands:
      - >-
        python train.py +experiment=vla_adapter data=libero_spatial benchmark=libero
        run_name=libero_calib_vla_adapter policy.max_steps=6000 'eval.every_steps=[1000,2000,4000]'
        benchmark.early_steps=1000 num_threads=1 eval.workers=1
    text: >-
      The action-only policy on a 6000-step schedule, all ten tasks at 1000, 2000 and 4000 steps: it stayed at
      the floor (it drops the bowl in some episodes), so the 20-80 % band is out of reach at a budget this CPU
      repeats over seeds; the budgets became 2000 / 4000.

  - id: libero_analysis
    kind: analysis
    title: "Analysis of u_t on LIBERO-Spatial: t-SNE, smoothness and the LAMs"
    runs:
      - {name: libero-uvt-upstream, dir: outputs/libero_cache_univla, do: [tsne, lam]}
      - {name: libero-villax-lam, dir: outputs/libero_cache_villax, do: [lam]}
      - {name: uvt-seed0, dir: outputs/libero_uvt_vla_adapter, do: [smoothness], group: uvt}
      - {name: action-seed0, dir: outputs/libero_vla_adapter_s0, do: [smoothness], group: action}
      - {name: uvt-seed1, dir: outputs/libero_uvt_vla_adapter_s1, do: [smoothness], group: uvt, figure: false}
      - {name: action-seed1, dir: outputs/libero_vla_adapter_s1, do: [smoothness], group: action, figure: false}
    smoothness_compare: {baseline: action, against: [uvt]}
    commands:
      - >-
        python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero run_until=targets
        run_name=libero_cache_univla num_threads=1
      - python -m uvt.analysis.tsne run_dir=outputs/libero_cache_univla
      - >-
        python train.py +experiment=two_head_vla_adapter lam=villax_like data=libero_spatial benchmark=libero
        run_until=codes run_name=libero_cache_villax num_threads=1
      - >-
        for r in libero_uvt_vla_adapter libero_uvt_vla_adapter_s1 libero_vla_adapter_s0 libero_vla_adapter_s1;
        do python -m uvt.analysis.smoothness run_dir=outputs/$r demos=30; done
    text: >-
      §IV-F on LIBERO's scenes: t-SNE of u_t (the shared MVAE) against a_t of the same samples, by task, k-NN
      folds grouped by demonstration; smoothness of four policies' open-loop actions on the held-out demos
      against the demos' own (docs/analysis.md); the two LAMs the LIBERO runs use.

  - id: calibration
    kind: report
    title: Calibration
    dirs: [outputs/calib_vla_adapter_5x50]
    tables: [I]
    commands:
      - >-
        python train.py +experiment=vla_adapter num_threads=1 run_name=calib_vla_adapter_5x50
        policy.max_steps=4000 'eval.every_steps=[1000,2000]' eval.trials_per_task=10
    text: >-
      The benchmark scale (conf/benchmark/default.yaml) puts the action-only baseline between 20 % and 80 % at
      the early budget, as VLA-Adapter on LIBERO (79.7 % at 10k steps, 94.6 % at 100k). Trained on all five
      single-arm tasks × 50 demos: PickPlaceCan and NutAssemblyRound stayed at zero, Lift and Door were
      learned, Stack barely. Hence: evaluate Lift, Stack and Door, budgets 1000 and 4000, 10 trials per task,
      3 seeds (docs/sweeps.md).

  - id: target_ablation
    kind: report
    title: "Table III analogue: what the VLA predicts (target_ablation)"
    dirs: [outputs/sweeps/target_ablation]
    tables: [III]
    commands:
      - python train.py -m +sweep=target_ablation
    design: {seeds: [0, 1, 2], episodes_per_task: 10, budgets: [1000, 4000]}
    compare:
      baseline: {target: action}
      against: [{target: uvt}, {target: two_head}]
      tasks: ["(suite)"]
    text: >-
      Table III: the VLA-Adapter-like policy (tiny Qwen2, regression head) on the action chunk, on the chunk
      plus a LAM-code head (two_head, each LAM), and on u_t; three seeds per variant sharing one LAM and MVAE.
      Lift, Stack and Door pooled, both budgets.

  - id: table_i
    kind: report
    title: "Table I analogue: per task, both heads (target_ablation, heads)"
    dirs: [outputs/sweeps/target_ablation, outputs/sweeps/heads]
    tables: [I]
    commands:
      - python train.py -m +sweep=target_ablation
      - python train.py -m +sweep=heads
    design: {seeds: [0, 1, 2], episodes_per_task: 10, budgets: [1000, 4000]}
    compare:
      baseline: {target: action}
      against: [{target: uvt}]
      within: [head, backbone]
    text: >-
      Action vs UVT per task at both budgets: regression head (target_ablation) and flow-matching head (the
      heads sweep, tiny PaliGemma, which also trains the regression head on that backbone), each against the
      action baseline of the same head and backbone.

  - id: step_budget
    kind: report
    title: "Table I analogue, perturbed: the LIBERO-Plus-like evaluation (step_budget)"
    dirs: [outputs/sweeps/step_budget]
    tables: [I, perturbation]
    commands:
      - python train.py -m +sweep=step_budget
    design: {seeds: [0, 1, 2], budgets: [1000, 4000]}
    compare:
      baseline: {target: action}
      against: [{target: uvt}]
      tasks: ["(suite)"]
    text: >-
      The regression-head policies under eval=perturbed's seven conditions (docs/perturbations.md). Only the
      none condition is valid (below): the sweep must run again before it says anything about robustness.
    invalid_perturbed: >-
      they were rendered with the wrong GL context (an env worker revisiting a task drew it with a later
      task's meshes; fixed on 2026-12-18 in uvt.sim.env.SimEnv.render_images, tests/sim/test_env.py), so
      every perturbed column of this sweep is invalid; the none column, rendered before any revisit, stands.

  - id: bimanual
    kind: report
    title: "Bimanual suite: action vs UVT on two arms (bimanual)"
    dirs: [outputs/sweeps/bimanual]
    tables: [I]
    commands:
      - python train.py -m +sweep=bimanual
    design: {seeds: [0], episodes_per_task: 10, budgets: [1000, 4000]}
    compare:
      baseline: {target: action}
      against: [{target: uvt}]
    text: >-
      The paper's dual-arm tasks, simulated (docs/bimanual.md): TwoArmLift, TwoArmHandover, TwoArmPegInHole,
      50 scripted demos each, the VLA-Adapter-like policy on a_t and on u_t. One seed per target: nothing is
      resolved. Lift Pot counts full successes only, the others half successes as 0.5.

  - id: uvt_loss
    kind: report
    title: "The paper's loss vs the release's (uvt_loss)"
    dirs: [outputs/sweeps/target_ablation, outputs/sweeps/uvt_loss]
    tables: [III]
    commands:
      - python train.py -m +sweep=target_ablation
      - python train.py -m +sweep=uvt_loss variant=uvt_l1_release seed=0,1,2
    design: {seeds: [0, 1, 2], episodes_per_task: 10, budgets: [1000, 4000]}
    compare:
      baseline: {variant: uvt}
      against: [{variant: uvt_l1_release}, {variant: uvt_l2_paper}]
      within: []
      tasks: ["(suite)"]
    text: >-
      The paper's UVT loss (L2, decode weight 0.5) against the release's (L1, decode weight 1.0), regression
      head. The paper's side is target_ablation's uvt variant (same LAM, MVAE, backbone and seeds), so the
      release's side runs at the same three seeds (the second command).

  - id: analysis
    kind: analysis
    title: "Analysis of u_t: t-SNE and smoothness (on the target_ablation runs)"
    runs:
      - {name: uvt-seed0, dir: "outputs/sweeps/target_ablation/seed=0,variant=uvt", do: [tsne, smoothness], group: uvt}
      - {name: action-seed0, dir: "outputs/sweeps/target_ablation/seed=0,variant=action", do: [smoothness], group: action}
      - {name: uvt-seed1, dir: "outputs/sweeps/target_ablation/seed=1,variant=uvt", do: [smoothness], group: uvt, figure: false}
      - {name: action-seed1, dir: "outputs/sweeps/target_ablation/seed=1,variant=action", do: [smoothness], group: action, figure: false}
      - {name: uvt-seed2, dir: "outputs/sweeps/target_ablation/seed=2,variant=uvt", do: [smoothness], group: uvt, figure: false}
      - {name: action-seed2, dir: "outputs/sweeps/target_ablation/seed=2,variant=action", do: [smoothness], group: action, figure: false}
    smoothness_compare: {baseline: action, against: [uvt]}
    commands:
      - python -m uvt.analysis.tsne "run_dir=outputs/sweeps/target_ablation/seed=0,variant=uvt"
      - >-
        for s in 0 1 2; do for v in uvt action; do
        python -m uvt.analysis.smoothness "run_dir=outputs/sweeps/target_ablation/seed=$s,variant=$v"; done; done
    text: >-
      §IV-F: u_t should group samples by task more than a_t, and a policy on u_t should act smoother. The
      t-SNE uses the sweep's shared MVAE; smoothness compares each policy's open-loop actions on held-out
      demos with the demos' own (docs/analysis.md).
