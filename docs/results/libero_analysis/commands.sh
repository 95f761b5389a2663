#!/usr/bin/env bash
# The commands that make this section's runs (docs/results.yaml).
python train.py +experiment=uvt_vla_adapter data=libero_spatial benchmark=libero run_until=targets run_name=libero_cache_univla num_threads=1
python -m uvt.analysis.tsne run_dir=outputs/libero_cache_univla
python train.py +experiment=two_head_vla_adapter lam=villax_like data=libero_spatial benchmark=libero run_until=codes run_name=libero_cache_villax num_threads=1
for r in libero_uvt_vla_adapter libero_uvt_vla_adapter_s1 libero_vla_adapter_s0 libero_vla_adapter_s1; do python -m uvt.analysis.smoothness run_dir=outputs/$r demos=30; done
