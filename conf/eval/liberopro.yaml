# LIBERO-PRO's perturbed suites (docs/libero.md#libero-pro), evaluation only: a base suite and its four
# perturbed copies in one run (`<base>_pro`: the base suite, then _swap, _object, _lan, _task), each under
# the base suite's protocol (its own init states, 10 wait steps, the base suite's step limit, BDDL
# success), reported per suite. One perturbation alone: eval.suite=libero_spatial_swap. Training stays
# on the base suite's demos (collection on a perturbed suite is refused). In a training run eval.suite
# follows data.suite: pass eval.suite=${data.suite}_pro after eval=liberopro.
defaults:
  - libero
  - _self_

name: liberopro
suite: libero_spatial_pro  # libero_{spatial,object,goal,10}_pro, or one of libero_<base>_{swap,object,lan,task}
