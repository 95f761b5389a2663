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
  What the paper's experiments look like at the scale this 2-core CPU affords: tiny models of the real
  architectures (uvt.policy.backbones), trained from scratch on scripted demonstrations. The LIBERO
  sections run on LIBERO's own libero_spatial scenes with its evaluation protocol (lite render,
  conf/benchmark/libero.yaml); the other sections on our robosuite tasks (docs/sim.md) at the scale of
  conf/benchmark/default.yaml. None of them are pretrained VLAs or comparable with published LIBERO
  numbers; they answer the paper's questions (does u_t help, which LAM, which loss) on the data we can
  make, and the claims table says which of them they resolve.
  Each sweep is resumable: the same command continues it, and this page can be regenerated at any
  point (unfinished sweeps show what they have and list what is missing).

# The claims table that opens the page: which section, comparison and cell answers each claim of the paper
# (uvt.report.results.claims). `paper` is the only typed number on the page: quoted from the paper, with its
# source. A section on new data (LIBERO scenes) plugs in by adding its section and its claims here.
claims:
  - claim: UVT vs action, first budget (LIBERO)
    paper: "95.0 vs 78.8 (+16.2), LIBERO-Spatial, 10k steps (Tables I, III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, last budget (LIBERO)
    paper: "98.6 vs 96.2 (+2.4), LIBERO-Spatial, 100k steps (Table I)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: UVT vs two-head UniVLA-like, first budget (LIBERO)
    paper: "95.0 vs 86.4 (+8.6), LIBERO-Spatial, 10k (Table III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: two_head, lam: univla_like}
    budget: early
  - claim: UVT vs two-head Villa-X-like, first budget (LIBERO)
    paper: "95.0 vs 83.2 (+11.8), LIBERO-Spatial, 10k (Table III)"
    section: libero_spatial
    method: {target: uvt}
    baseline: {target: two_head, lam: villax_like}
    budget: early
  - claim: release's loss vs the paper's, first budget (LIBERO)
    paper: "trains with L2 + 0.5 L1 decode (Sec. IV-A); no number for the release's"
    section: libero_loss
    method: {target.align_loss: l1}
    baseline: {target.align_loss: "null"}
    budget: early
  - claim: release's loss vs the paper's, last budget (LIBERO)
    paper: "no number for the release's"
    section: libero_loss
    method: {target.align_loss: l1}
    baseline: {target.align_loss: "null"}
    budget: late
  - claim: UVT vs action, flow-matching head, first budget (LIBERO)
    paper: "no pi0.5 number at 10k; \"UVT improves convergence speed\" on both (Sec. I)"
    section: libero_heads
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, flow-matching head, last budget (LIBERO)
    paper: "98.4 vs 98.4 (+0.0), pi0.5, LIBERO-Spatial, final (Table II)"
    section: libero_heads
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: u_t groups tasks more than a_t (LIBERO)
    paper: "t-SNE figure, no number (Sec. IV-F)"
    section: libero_analysis
    measure: clustering
    label: task
  - claim: UVT's actions smoother than action's (LIBERO)
    paper: "smoothness figure, no number (Sec. IV-D, IV-F)"
    section: libero_analysis
    measure: smoothness
    method: uvt
    baseline: action
  - claim: UVT vs action, first budget (robosuite)
    paper: "95.0 vs 78.8 (+16.2), LIBERO-Spatial, 10k steps (Tables I, III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: action}
    budget: early
  - claim: UVT vs action, last budget (robosuite)
    paper: "98.6 vs 96.2 (+2.4), LIBERO-Spatial, 100k steps (Table I)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: UVT vs two-head UniVLA-like, first budget (robosuite)
    paper: "95.0 vs 86.4 (+8.6), LIBERO-Spatial, 10k (Table III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: two_head, lam: univla_like}
    budget: early
  - claim: UVT vs two-head Villa-X-like, first budget (robosuite)
    paper: "95.0 vs 83.2 (+11.8), LIBERO-Spatial, 10k (Table III)"
    section: target_ablation
    method: {target: uvt}
    baseline: {target: two_head, lam: villax_like}
    budget: early
  - claim: UVT vs action, flow-matching head, last budget (robosuite)
    paper: "96.9 vs 96.2 (+0.7), pi0.5, LIBERO average, final (Table II)"
    section: table_i
    method: {target: uvt, head: flow_matching}
    baseline: {target: action, head: flow_matching}
    budget: late
  # The perturbed claim (paper: 81.5 vs 34.0 on LIBERO-Plus Spatial at 10k) is left out until the
  # step_budget sweep is run again: its perturbed episodes were rendered with the wrong GL context (see
  # that section's text), so they cannot answer it.
  - claim: UVT vs action on two-arm tasks, last budget (robosuite)
    paper: "54 vs 38 (+16) %, real Lift Pot, 50 trials (Sec. IV-D)"
    section: bimanual
    method: {target: uvt}
    baseline: {target: action}
    budget: late
  - claim: u_t groups tasks more than a_t (robosuite)
    paper: "t-SNE figure, no number (Sec. IV-F)"
    section: analysis
    measure: clustering
    label: task
  - claim: UVT's actions smoother than action's (robosuite)
    paper: "smoothness figure, no number (Sec. IV-D, IV-F)"
    section: analysis
    measure: smoothness
    method: uvt
    baseline: action
  - claim: release's loss vs the paper's, first budget (robosuite)
    paper: "trains with L2 + 0.5 L1 decode (Sec. IV-A); no number for the release's"
    section: uvt_loss
    method: {variant: uvt_l1_release}
    baseline: {variant: uvt}
    budget: early
  - claim: release's loss vs the paper's, last budget (robosuite)
    paper: "no number for the release's"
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
  - section: target_ablation
    budget: early
    power: 0.8
    seeds: [3, 4, 6, 10]
    trials_per_task: [10, 20, 50]

sections:
  - id: default_run
    kind: run
    title: Default run
    dir: docs/results/default_run
    commands:
      - python train.py +experiment=uvt_pi05
    text: >-
      The README's main command (flow-matching UVT, tiny PaliGemma backbone) with an empty cache: 50
      scripted demos each of Lift and Door (64 px, two cameras), the UniVLA-like LAM, the MVAE, u_t, 4000
      policy steps, evaluated at 1000, 2000 and 4000 steps on 20 trials per task. The default was narrowed
      to these two tasks (until 2026-12-18 it trained on all five single-arm tasks, two of which it never
      learned) so that its printed result shows the policy learning within the budget of a cold run on a
      2-core machine; the benchmark sweeps below train on all five. This record ran with num_threads=1
      data.workers=1 eval.workers=1 beside two other jobs on the 2-core machine (its stage table below
      gives the seconds). Its metrics.json and evaluation tables are kept
      here; the stages ran once each (a second run takes every upstream stage from the cache), the policy
      stage includes the three evaluations. A smoke-scale default, not a benchmark number.

  - id: libero_spatial
    kind: report
    title: "LIBERO-Spatial scenes: action, two-head and UVT, regression head (the main claim, Table III)"
    dirs: [outputs/libero_vla_adapter_s0, outputs/libero_vla_adapter_s1, outputs/libero_uvt_vla_adapter,
           outputs/libero_uvt_vla_adapter_s1, outputs/libero_two_head_univla_vla_adapter,
           outputs/libero_two_head_univla_vla_adapter_s1, outputs/libero_two_head_villax_vla_adapter,
           outputs/libero_two_head_villax_vla_adapter_s1, outputs/libero_uvt_vla_adapter_s2,
           outputs/libero_two_head_univla_vla_adapter_s2]
    tables: [III, I]
    outcomes: true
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
      The paper's main claim and its Table III on LIBERO's own scenes (libero_spatial: ten
      pick-and-place tasks, LIBERO's fixed init states, its 220-step limit and 10 wait steps), at the
      scale this CPU affords: the VLA-Adapter-like policy (tiny Qwen2, regression head) trained from
      scratch on 30 scripted demonstrations per task (64 px, agentview + wrist, lite render), on the
      action chunk, on the action chunk plus a head for a LAM's code (two-head, UniVLA-like or
      Villa-X-like LAM), or on u_t (the UniVLA-like LAM and the MVAE trained once on the same demos,
      shared by the seeds). Every target runs the same 4000-step schedule and is evaluated at 2000 and
      4000 steps on 10 trials per task (100 episodes per evaluation, init states 0-9). These are
      lite-render, from-scratch, CPU-scale numbers, not comparable with published LIBERO results. The
      baseline sits near the floor at both budgets (see the calibration below), so this section answers
      whether UVT lifts the policy off the floor sooner, not the paper's 78.8-vs-95.0 regime. The jobs
      ran two to four side by side on the 2-core machine (one thread each), the two-head ones last. A
      few evaluation workers were killed by the kernel's
      out-of-memory killer while tests ran beside them, and their episodes count as failures (reason
      worker_crash in the table of how episodes end). The design was two seeds per target; UVT and the
      UniVLA-like two-head got a third seed after a look at the two-seed interval, so those seeds are
      exploratory and the claims table keeps the design's verdict apart from them.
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
      The UVT policy of the section above trained with the authors' release's loss (L1 between û_t and
      u_t, decode weight 1.0: target.align_loss=l1 target.decode_weight=1.0) against the paper's (L2,
      γ = 0.5; target.align_loss=null is the regression head's default, L2), on the same demos, LAM,
      MVAE and schedule; its baseline is the UVT seeds above. The release's seed 1 was stopped after its
      early evaluation when a sitting ended and resumed to 4000 steps from its checkpoint by the same
      command in the next (a resumed run's later half ran beside other jobs).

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
      The LIBERO benchmark (conf/benchmark/libero.yaml) was meant to be calibrated like the robosuite
      one: the action baseline between 20 % and 80 % at the early budget. This run trained the
      action-only policy for a 6000-step schedule and evaluated it on all ten libero_spatial tasks
      (10 trials each) at 1000, 2000 and 4000 steps; it was stopped after the 4000-step evaluation to
      free the core for the runs above. The baseline stayed at the floor (it grasps and drops the
      bowl in some episodes from 2000 steps on; the table below), so the 20-80 % band is out of reach at
      a budget this CPU can repeat over seeds (one job's wall time: the footnote). The early / late
      budgets became 2000 / 4000 steps. Its schedule is longer than the runs above (the learning rate
      at a given step is higher), so it is reported apart and not pooled with them.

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
      The t-SNE of §IV-F on LIBERO's scenes: u_t of the LIBERO MVAE (the one the UVT runs above share)
      against the raw action chunk a_t of the same 2000 samples, coloured by task (one suite here, so no
      suite panel). k-NN accuracy is computed in the original spaces with the folds grouped by
      demonstration (docs/analysis.md). Smoothness compares the actions the four policies of the
      LIBERO-Spatial section (final checkpoints, 4000 steps) execute open-loop on all 30 held-out
      demonstrations (3 per task) with the demonstrations' own (the scripted experts'
      actions are far rougher than either policy's). The LAM table measures the two LAMs the LIBERO runs
      use (UniVLA-like: UVT and its two-head; Villa-X-like: its two-head) on held-out demos.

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
      The benchmark scale (conf/benchmark/default.yaml, used by every sweep) was chosen so that the
      action-only baseline sits between 20 % and 80 % at the early budget and clearly higher at the late
      one, as VLA-Adapter does on LIBERO (79.7 % at 10k steps, 94.6 % at 100k). This run trained the
      VLA-Adapter-like policy (tiny Qwen2 backbone, bridge-attention regression head, target=action) on
      all five single-arm tasks × 50 scripted demos (64 px, agentview and wrist cameras) and evaluated
      every task at three budgets. PickPlaceCan and NutAssemblyRound stayed at zero at every budget,
      Lift and Door were learned and improved with steps, Stack was barely solved. Hence the benchmark:
      train on all five tasks (the hard ones stay in the data, as LIBERO suites mix easy and hard
      tasks), evaluate on Lift, Stack and Door, early budget 1000 and late budget 4000 steps (1 : 4
      instead of the paper's 1 : 10, which this CPU cannot afford), 10 trials per task and 3 seeds.
      The two unevaluated tasks also have the longest horizons, which a failing policy always runs to
      the end: dropping them halves the evaluation time. Both budgets come from one run (evaluation at
      1000 on the way to 4000), so the early number is taken mid-schedule (docs/sweeps.md).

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
      The paper's LAM-regularisation ablation (its Table III, VLA-Adapter on LIBERO-Spatial): the
      VLA-Adapter-like policy (tiny Qwen2, regression head) trained on the action chunk, on the action
      chunk plus an auxiliary head predicting each LAM's code (two_head, with the UniVLA-like and the
      Villa-X-like LAM), and on u_t (UVT, u_t fused from a_t and the UniVLA-like LAM's code). Three
      seeds per variant; the LAM and the MVAE are shared by the seeds (upstream_seed), as the paper
      trains the MVAE once. Success on Lift, Stack and Door pooled, at both budgets.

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
      Action vs UVT per task and for the suite, at both budgets, for the regression head (the
      target_ablation runs: VLA-Adapter-like, tiny Qwen2) and the flow-matching head (the heads sweep:
      pi0.5-like, tiny PaliGemma, which also trains the regression head on the same backbone so that the
      head is the only change there). Two-head rows of target_ablation appear too; the comparisons are
      UVT against the action baseline of the same head and backbone.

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
      The same regression-head policies evaluated under the seven conditions of eval=perturbed (none, and
      six perturbations of camera, lighting, colours, robot initial state, language and sensor noise;
      docs/perturbations.md) at both budgets, fewer trials per condition (the sweep's yaml says how many).
      The paper's claim is that u_t makes the policy more robust to such shifts. Only the none condition
      is a valid measurement (below); the sweep must run again before it says anything about robustness.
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
      The paper's real dual-arm tasks, simulated (docs/bimanual.md): TwoArmLift (synchronisation),
      TwoArmHandover (cooperation) and TwoArmPegInHole (precision), two Pandas side by side, 50 scripted
      demos per task, frontview and the right arm's wrist camera at 64 px, mixed 14-d and 12-d actions.
      The VLA-Adapter-like policy at the benchmark's budgets and trials, trained on the action chunk and
      on u_t (a UniVLA-like LAM and an MVAE trained on these demos). One seed per target (the budget of
      this sitting; the sweep's yaml says how to add seeds), so each interval is the Wilson interval of
      one seed's trials and says nothing about seed-to-seed spread. The paper scores Lift Pot with full
      success only; the other two tasks count half successes as 0.5 (each run's evaluation table, under
      docs/results/runs/, counts full and half apart). The benchmark scale was calibrated on the
      single-arm suite, not on this one: the table shows where the two-arm tasks sit at that scale.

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
      The UVT policy loss as the paper writes it (L2 between predicted and target u_t, decode weight
      gamma 0.5) against the authors' release (L1, decode weight 1.0), both on the regression head. The
      paper's side is target_ablation's uvt variant, whose target config is the paper's loss
      (align_loss null = L2 for a regression head, decode_weight 0.5) with the same LAM, MVAE, backbone
      and seeds; so the release's side runs at the same three seeds (the second command) instead of the
      sweep's own one-seed pair (python train.py -m +sweep=uvt_loss, whose uvt_l2_paper job repeats
      target_ablation's uvt seed 0 under another name). The rows of target_ablation's variants are in that
      section's table and are not repeated here.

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
      The paper's §IV-F: u_t should group samples by task more than the raw action chunk a_t does, and a
      policy trained on u_t should execute smoother actions. The t-SNE uses the u_t of the sweep's shared
      MVAE (the same for every seed); smoothness compares the actions each policy executes open-loop on
      held-out demonstrations with the demonstrations' own (docs/analysis.md).
