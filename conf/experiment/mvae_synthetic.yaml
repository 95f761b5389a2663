# @package _global_
# The MVAE stage alone on synthetic (action chunk, code) pairs generated in code: codes depend on the
# chunk plus noise. Checks the release's convergence targets (val action L1 < 0.05, code acc > 99 %).
defaults:
  - override /mvae: release
run_name: mvae_synthetic
run_until: targets
mvae:
  source: synthetic
  max_steps: 3000
