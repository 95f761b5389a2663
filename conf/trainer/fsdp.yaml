# FSDP (fully sharded data parallel) for the real backbones (backbone=paligemma, backbone=qwen25_0p5b)
# on N GPUs (nccl); the upstream LAM / MVAE builds run single-process (docs/scaleout.md). FSDP needs
# CUDA: the config is checked on CPU (tests/test_ddp.py) but runs only on GPUs.
#   python train.py +experiment=uvt_pi05 backbone=paligemma backbone.pretrained_path=/models/paligemma-3b-pt-224 \
#       trainer=fsdp eval=none                    (then: python eval.py ckpt_path=outputs/uvt_pi05/policy.ckpt)
# Rollout evaluation during training is refused under FSDP with several ranks (rank 0 cannot run a
# sharded model alone): use eval=none and evaluate policy.ckpt afterwards.
accelerator: gpu
devices: auto              # processes per node: all visible GPUs
num_nodes: 1
precision: bf16-mixed      # bf16 autocast, as trainer=gpu / trainer=ddp; FSDP's own casting: strategy.mixed_precision
deterministic: false
enable_progress_bar: true
activation_checkpointing: false   # uvt: true = recompute each auto-wrapped layer in backward (less memory, slower)
strategy:
  _target_: lightning.pytorch.strategies.FSDPStrategy
  # One FSDP unit per transformer layer (uvt imports these paths into the class set of FSDP's
  # ModuleWrapPolicy; classes a model does not contain are ignored). The heads stay in the root unit.
  auto_wrap_policy:
    - transformers.models.gemma.modeling_gemma.GemmaDecoderLayer        # PaliGemma's Gemma LM (pi0 / pi0.5)
    - transformers.models.gemma2.modeling_gemma2.Gemma2DecoderLayer     # PaliGemma 2's Gemma 2 LM
    - transformers.models.qwen2.modeling_qwen2.Qwen2DecoderLayer        # Qwen2.5 LM (VLA-Adapter)
    - transformers.models.siglip.modeling_siglip.SiglipEncoderLayer     # the SigLIP vision tower of both
  # What FSDP casts (uvt builds torch's MixedPrecision from the dtype names). All float32: FSDP keeps and
  # all-gathers fp32 weights and reduces fp32 gradients, Lightning's autocast runs the matmuls in bf16: the
  # numerics of bf16-mixed under DDP (fp32 residual stream, exact normalisation statistics and RoPE
  # buffers, fp32 batch inputs). Lightning's default for bf16-mixed casts all of them, the batch's
  # actions and targets included, to bf16. param_dtype=bfloat16 halves all-gather traffic and memory
  # at the cost of bf16 weights in compute.
  mixed_precision:
    param_dtype: float32
    reduce_dtype: float32
    buffer_dtype: float32
  sharding_strategy: FULL_SHARD   # SHARD_GRAD_OP: fewer all-gathers, more memory; HYBRID_SHARD across nodes
  state_dict_type: full           # last.ckpt / policy.ckpt as one file that load_policy and eval.py read
  cpu_offload: false
  limit_all_gathers: true
  timeout:
    _target_: datetime.timedelta
    minutes: 180
