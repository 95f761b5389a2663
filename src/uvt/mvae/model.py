"""The multimodal VAE that builds Unified Visuomotor Targets (paper §III-C).

Two encoders map the action chunk a_t and the LAM code z_t to diagonal Gaussians over u; a weighted
product of experts fuses them (learnable positive scalars alpha_a, alpha_z); u_t is the fused mean;
decoders reconstruct the chunk and the code tokens.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def poe_fuse(mu_a: Tensor, var_a: Tensor, mu_z: Tensor, var_z: Tensor,
             alpha_a: Tensor | float, alpha_z: Tensor | float) -> tuple[Tensor, Tensor]:
    """Weighted precision fusion, exactly as the paper writes it.

    tau = alpha_a * tau_a + alpha_z * tau_z,   mu = (alpha_a tau_a mu_a + alpha_z tau_z mu_z) / tau,
    with tau = 1 / var element-wise. Inputs (B, D); alphas positive scalars or 0-d tensors.
    Returns the fused (mu, var), each (B, D).
    """
    tau_a = 1.0 / var_a
    tau_z = 1.0 / var_z
    wa = alpha_a * tau_a
    wz = alpha_z * tau_z
    tau = wa + wz
    mu = (wa * mu_a + wz * mu_z) / tau
    return mu, 1.0 / tau


def kl_standard_normal(mu: Tensor, var: Tensor) -> Tensor:
    """Element-wise KL( N(mu, var) || N(0, 1) ) = 0.5 (var + mu^2 - 1 - log var); no reduction."""
    return 0.5 * (var + mu.pow(2) - 1.0 - torch.log(var))


def mlp(n_in: int, n_out: int, hidden: int, depth: int) -> nn.Sequential:
    """`depth` hidden layers of width `hidden` with SiLU, then a linear output layer."""
    layers: list[nn.Module] = []
    d = n_in
    for _ in range(depth):
        layers += [nn.Linear(d, hidden), nn.SiLU()]
        d = hidden
    layers.append(nn.Linear(d, n_out))
    return nn.Sequential(*layers)


class GaussianEncoder(nn.Module):
    """MLP -> (mu, log var). The log-variance bias starts at `logvar_bias` (release: -2 action, +1 code),
    so at initialisation the action expert is the more confident one."""

    def __init__(self, n_in: int, latent_dim: int, hidden: int, depth: int, logvar_bias: float):
        super().__init__()
        self.net = mlp(n_in, 2 * latent_dim, hidden, depth)
        self.latent_dim = latent_dim
        with torch.no_grad():
            self.net[-1].bias[latent_dim:].fill_(logvar_bias)

    def forward(self, x: Tensor) -> tuple[Tensor, Tensor]:
        mu, logvar = self.net(x).chunk(2, dim=-1)
        # Clamp keeps the precision finite when one expert becomes extremely (un)confident.
        return mu, logvar.clamp(-10.0, 10.0)


class MVAE(nn.Module):
    """Encoders f_a, f_z, weighted PoE fusion, decoders g_a, g_z.

    Actions enter in normalised units ([-1, 1], see ``uvt.data.normalize``), shape (B, chunk, action_dim);
    codes are int64 indices (B, num_tokens) in [0, codebook_size).
    """

    def __init__(self, chunk: int, action_dim: int, num_tokens: int, codebook_size: int,
                 latent_dim: int = 32, hidden: int = 256, depth: int = 2,
                 logvar_bias_action: float = -2.0, logvar_bias_code: float = 1.0,
                 learn_alpha: bool = True, init_log_alpha: float = 0.0):
        super().__init__()
        self.chunk, self.action_dim = chunk, action_dim
        self.num_tokens, self.codebook_size = num_tokens, codebook_size
        self.latent_dim = latent_dim
        n_act = chunk * action_dim
        self.action_encoder = GaussianEncoder(n_act, latent_dim, hidden, depth, logvar_bias_action)
        self.code_encoder = GaussianEncoder(num_tokens * codebook_size, latent_dim, hidden, depth, logvar_bias_code)
        self.action_decoder = mlp(latent_dim, n_act, hidden, depth)
        self.code_decoder = mlp(latent_dim, num_tokens * codebook_size, hidden, depth)
        # alpha = exp(log_alpha) keeps the weights positive; init 0 -> alpha = 1 (release).
        self.log_alpha_a = nn.Parameter(torch.tensor(float(init_log_alpha)), requires_grad=learn_alpha)
        self.log_alpha_z = nn.Parameter(torch.tensor(float(init_log_alpha)), requires_grad=learn_alpha)

    @property
    def alpha_a(self) -> Tensor:
        return self.log_alpha_a.exp()

    @property
    def alpha_z(self) -> Tensor:
        return self.log_alpha_z.exp()

    def encode(self, actions: Tensor, codes: Tensor, code_valid: Tensor | None = None) -> dict[str, Tensor]:
        """Fused posterior. Where ``code_valid`` is False the code expert is left out (action-only
        posterior), so a sample with a missing code never sees a made-up one."""
        mu_a, logvar_a = self.action_encoder(actions.flatten(1))
        onehot = F.one_hot(codes, self.codebook_size).flatten(1).to(mu_a.dtype)
        mu_z, logvar_z = self.code_encoder(onehot)
        var_a, var_z = logvar_a.exp(), logvar_z.exp()
        alpha_z = self.alpha_z
        if code_valid is not None:
            alpha_z = alpha_z * code_valid.to(mu_a.dtype).unsqueeze(-1)
        mu, var = poe_fuse(mu_a, var_a, mu_z, var_z, self.alpha_a, alpha_z)
        return {"mu": mu, "var": var, "mu_a": mu_a, "var_a": var_a, "mu_z": mu_z, "var_z": var_z}

    def decode_actions(self, u: Tensor) -> Tensor:
        return self.action_decoder(u).view(-1, self.chunk, self.action_dim)

    def decode_code_logits(self, u: Tensor) -> Tensor:
        return self.code_decoder(u).view(-1, self.num_tokens, self.codebook_size)

    def forward(self, actions: Tensor, codes: Tensor, code_valid: Tensor | None = None,
                sample: bool = True) -> dict[str, Tensor]:
        post = self.encode(actions, codes, code_valid)
        u = post["mu"]
        z = u + post["var"].sqrt() * torch.randn_like(u) if sample else u
        post["u"] = u
        post["actions_hat"] = self.decode_actions(z)
        post["code_logits"] = self.decode_code_logits(z)
        return post

    @torch.no_grad()
    def targets(self, actions: Tensor, codes: Tensor) -> Tensor:
        """u_t = fused mean, the regression target for the VLA."""
        return self.encode(actions, codes)["mu"]
