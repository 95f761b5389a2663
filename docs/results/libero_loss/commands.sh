#!/usr/bin/env bash
# The commands that make this section's runs (docs/results.yaml).
python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero run_name=libero_uvt_l1_release_vla_adapter seed=0 target.align_loss=l1 target.decode_weight=1.0 policy.max_steps=4000 'eval.every_steps=[2000]' benchmark.early_steps=1000 num_threads=1 eval.workers=1
python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero run_name=libero_uvt_l1_release_vla_adapter_s1 seed=1 target.align_loss=l1 target.decode_weight=1.0 policy.max_steps=4000 'eval.every_steps=[2000]' benchmark.early_steps=1000 num_threads=1 eval.workers=1
