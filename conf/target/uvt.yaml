# UVT: predict u_t (D = MVAE latent_dim) and decode with a trainable copy of the MVAE's action decoder.
_target_: uvt.policy.targets.UVTTarget
name: uvt
align_loss: null             # regression heads: null -> l2 (paper); l1 = the authors' release. Flow heads: must be null
decode_weight: 0.5           # gamma (paper 0.5; the release uses 1.0)
decode_loss: l1
decode_grad_to_policy: true  # false: the decode loss trains g_a only (u_hat detached)
tokens: 1                    # u_t laid out as tokens x (D / tokens) for the head
# Flow heads (docs/policy.md#uvt-on-the-flow-matching-head): how the head sees u, and when the decode term applies.
standardize: none            # none | per_dim (training mean/std of each dim) | global (one std, as latent diffusion)
decode_time: all             # all | one_minus_t (weight 1 - t) | below (only flow times t < decode_t_max)
decode_t_max: 0.5
