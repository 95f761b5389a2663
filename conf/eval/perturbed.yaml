# LIBERO-Plus-style evaluation: every task under each perturbation (the unperturbed run included),
# reported per perturbation. Each entry is a conf/perturbation/<kind>.yaml node (override its
# strength with e.g. eval.perturbations.camera.strength=1.0); `null` is the unperturbed baseline.
defaults:
  - standard
  - _self_     # first, so that the unperturbed baseline is the first column
  - /perturbation@perturbations.camera: camera
  - /perturbation@perturbations.lighting: lighting
  - /perturbation@perturbations.color: color
  - /perturbation@perturbations.init_state: init_state
  - /perturbation@perturbations.sensor_noise: sensor_noise
  - /perturbation@perturbations.language: language

name: perturbed
trials_per_task: 10
perturbations:
  none: null
