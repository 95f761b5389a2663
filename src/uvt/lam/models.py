"""The two LAMs trained here, both following ``uvt.lam.protocol``.

* ``FeatureLAM`` (univla_like): an inverse-dynamics head reads features of (v_t, v_{t+k}) and emits N
  quantised tokens; a forward decoder predicts the *features* of v_{t+k} from features of v_t and the
  tokens. Targets come from an EMA copy of the LAM's own encoder (stop-gradient), layer-normalised
  per cell; a small (half-resolution) pixel reconstruction of v_t anchors the encoder so the feature space cannot
  collapse to a constant. Optionally a first stage feeds the instruction to the decoder with a
  separate "task-irrelevant" codebook, which is then frozen while the exported (task-centric) codes
  are learnt, as UniVLA does.
* ``PixelLAM`` (villax_like): the inverse-dynamics head reads the pixel pair; the decoder predicts the
  pixels of v_{t+k} from v_t and the tokens.

Both predict residuals (future = current + predicted change), so "nothing moves" is free and the
codes carry only the change.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F
from torch import nn

from .nets import ConvEncoder, GridConditioner, InstructionEmbedding, PixelDecoder, TokenHead, channel_layernorm
from .protocol import check_frames, check_indices, frames_to_unit
from .quantize import build_quantizer


class LAMBase(nn.Module):
    """Shared protocol plumbing: input checks, eval-mode encode/decode, metadata attributes."""

    prediction_space = "pixels"  # or "features": what ``decode`` / ``predict_future`` return

    def __init__(self, image_size: int, num_tokens: int, codebook_size: int, code_dim: int,
                 quantizer: dict | None):
        super().__init__()
        if num_tokens < 1:
            raise ValueError(f"num_tokens must be >= 1, got {num_tokens}")
        self.image_size = int(image_size)
        self.num_tokens = int(num_tokens)
        self.codebook_size = int(codebook_size)
        self.code_dim = int(code_dim)
        self.quantizer = build_quantizer(quantizer, code_dim, codebook_size)
        # Set by build_lam from the config: which camera and which gap the codes were trained on.
        self.view_index = 0
        self.frame_gap = 8

    # -- subclasses implement -------------------------------------------------------------------
    def _tokens(self, x_t: torch.Tensor, x_tk: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _predict(self, x_t: torch.Tensor, q: torch.Tensor, x_tk: torch.Tensor | None) -> torch.Tensor:
        """Future prediction from v_t and quantised codes (x_tk only for auxiliary codes)."""
        raise NotImplementedError

    def _target(self, x_tk: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def losses(self, v_t: torch.Tensor, v_tk: torch.Tensor, instruction: list[str] | None = None) -> dict:
        raise NotImplementedError

    def after_optimizer_step(self) -> None:
        """Hook for EMA targets."""

    # -- protocol ---------------------------------------------------------------------------------
    def _inputs(self, v_t, v_tk=None):
        check_frames(v_t, self.image_size, "v_t")
        if v_tk is None:
            return frames_to_unit(v_t), None
        check_frames(v_tk, self.image_size, "v_tk")
        if v_tk.shape[0] != v_t.shape[0]:
            raise ValueError(f"v_t and v_tk batch sizes differ: {v_t.shape[0]} vs {v_tk.shape[0]}")
        return frames_to_unit(v_t), frames_to_unit(v_tk)

    def _require_initialised(self):
        if not self.quantizer.initialised:
            raise RuntimeError(f"{type(self).__name__}: the VQ codebook is not initialised (k-means init "
                               "runs on the first training batch): train it or load a checkpoint")

    @torch.no_grad()
    def encode(self, v_t: torch.Tensor, v_tk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(indices int64 (B, N), quantised (B, N, C)). Always in eval mode: never moves the codebook."""
        x_t, x_tk = self._inputs(v_t, v_tk)
        self._require_initialised()
        was = self.training
        self.eval()
        try:
            q, idx, _ = self.quantizer(self._tokens(x_t, x_tk))
        finally:
            self.train(was)
        return idx, q

    @torch.no_grad()
    def decode(self, v_t: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        """Predicted future from v_t and code indices: pixels in [0, 1] (B, 3, H, W) for a pixel LAM,
        target-space features (B, F, 8, 8) for a feature LAM. Diagnostics only."""
        x_t, _ = self._inputs(v_t)
        check_indices(indices, self.num_tokens, self.codebook_size, "indices")
        if indices.shape[0] != v_t.shape[0]:
            raise ValueError(f"indices batch {indices.shape[0]} != v_t batch {v_t.shape[0]}")
        was = self.training
        self.eval()
        try:
            out = self._predict(x_t, self.quantizer.indices_to_codes(indices.to(x_t.device).long()), None)
        finally:
            self.train(was)
        return self._to_output(out)

    @torch.no_grad()
    def predict_future(self, v_t: torch.Tensor, v_tk: torch.Tensor,
                       indices: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(prediction from v_t and the given indices, target from v_tk), both in the LAM's prediction
        space; auxiliary codes (a frozen first-stage codebook) come from the true pair. For metrics."""
        x_t, x_tk = self._inputs(v_t, v_tk)
        check_indices(indices, self.num_tokens, self.codebook_size, "indices")
        was = self.training
        self.eval()
        try:
            pred = self._predict(x_t, self.quantizer.indices_to_codes(indices.to(x_t.device).long()), x_tk)
            target = self._target(x_tk)
        finally:
            self.train(was)
        return self._to_output(pred), self._to_output(target)

    def _to_output(self, y: torch.Tensor) -> torch.Tensor:
        return ((y + 1.0) * 0.5).clamp(0.0, 1.0) if self.prediction_space == "pixels" else y


class PixelLAM(LAMBase):
    """villax_like: pixel-space forward model. ``idm_input``: "pixels" (the IDM convolves the stacked
    pair and its difference) or "features" (it reads the frame encoder's features of both frames,
    the encoder the decoder also uses)."""

    prediction_space = "pixels"

    def __init__(self, image_size: int = 64, num_tokens: int = 4, codebook_size: int = 32, code_dim: int = 32,
                 width: int = 32, feat_dim: int = 64, cond_channels: int = 16, idm_input: str = "features",
                 quantizer: dict | None = None):
        super().__init__(image_size, num_tokens, codebook_size, code_dim, quantizer)
        if idm_input not in ("pixels", "features"):
            raise ValueError(f"idm_input={idm_input!r}: valid choices are ('pixels', 'features')")
        self.idm_input = idm_input
        self.frame_encoder = ConvEncoder(3, width, feat_dim, image_size)
        if idm_input == "pixels":
            # both frames and their difference: motion is then one conv away
            self.idm_stem = ConvEncoder(9, width, feat_dim, image_size)
        self.idm_head = TokenHead(feat_dim if idm_input == "pixels" else 3 * feat_dim, feat_dim, num_tokens, code_dim)
        self.cond = GridConditioner(num_tokens * code_dim, cond_channels)
        self.decoder = PixelDecoder(feat_dim + cond_channels, width, image_size, out_ch=3)

    def _tokens(self, x_t, x_tk, f_t=None):
        if self.idm_input == "pixels":
            return self.idm_head(self.idm_stem(torch.cat([x_t, x_tk, x_tk - x_t], 1)))
        f_t = self.frame_encoder(x_t) if f_t is None else f_t
        f_tk = self.frame_encoder(x_tk)
        return self.idm_head(torch.cat([f_t, f_tk, f_tk - f_t], 1))

    def _predict(self, x_t, q, x_tk=None, f_t=None):
        f_t = self.frame_encoder(x_t) if f_t is None else f_t
        return x_t + self.decoder(torch.cat([f_t, self.cond(q)], 1))

    def _target(self, x_tk):
        return x_tk

    def losses(self, v_t, v_tk, instruction=None):
        x_t, x_tk = self._inputs(v_t, v_tk)
        f_t = self.frame_encoder(x_t)  # shared by the inverse-dynamics head and the decoder
        q, idx, q_loss = self.quantizer(self._tokens(x_t, x_tk, f_t))
        recon = F.mse_loss(self._predict(x_t, q, f_t=f_t), x_tk)
        return {"loss": recon + q_loss, "recon": recon.detach(), "quant": q_loss.detach(), "indices": idx,
                "codebook_size": self.codebook_size}


class FeatureLAM(LAMBase):
    """univla_like: feature-space forward model with an EMA target encoder."""

    prediction_space = "features"

    def __init__(self, image_size: int = 64, num_tokens: int = 4, codebook_size: int = 16, code_dim: int = 32,
                 width: int = 32, feat_dim: int = 64, cond_channels: int = 16, ema_decay: float = 0.99,
                 anchor_weight: float = 1.0, language_stage: bool = False, language_tokens: int = 1,
                 language_codebook_size: int = 4, text_dim: int = 64, quantizer: dict | None = None):
        super().__init__(image_size, num_tokens, codebook_size, code_dim, quantizer)
        if not 0.0 <= ema_decay < 1.0:
            raise ValueError(f"ema_decay must be in [0, 1), got {ema_decay} (0 = stop-gradient of the online encoder)")
        self.ema_decay = float(ema_decay)
        self.anchor_weight = float(anchor_weight)
        self.encoder = ConvEncoder(3, width, feat_dim, image_size)
        self.target_encoder = copy.deepcopy(self.encoder) if ema_decay > 0 else None
        if self.target_encoder is not None:
            self.target_encoder.requires_grad_(False)
        self.idm_head = TokenHead(3 * feat_dim, feat_dim, num_tokens, code_dim)
        self.cond = GridConditioner(num_tokens * code_dim, cond_channels)
        self.decoder = nn.Sequential(
            nn.Conv2d(feat_dim + cond_channels, 2 * feat_dim, 3, padding=1), nn.GroupNorm(8, 2 * feat_dim), nn.SiLU(),
            nn.Conv2d(2 * feat_dim, 2 * feat_dim, 3, padding=1), nn.GroupNorm(8, 2 * feat_dim), nn.SiLU(),
            nn.Conv2d(2 * feat_dim, feat_dim, 1))
        nn.init.zeros_(self.decoder[-1].weight)  # residual starts as "no change"
        nn.init.zeros_(self.decoder[-1].bias)
        # The anchor only has to keep features informative, so it reconstructs v_t at half resolution
        # (at least 32 px): the full-resolution decoder cost more than the rest of the model.
        self.anchor_size = max(32, image_size // 2)
        self.anchor = PixelDecoder(feat_dim, width, self.anchor_size, out_ch=3) if anchor_weight > 0 else None
        self.language_stage = bool(language_stage)
        # stage 1 = instruction-conditioned, task-irrelevant codes; stage 2 = the exported codes.
        self.register_buffer("stage", torch.tensor(1 if language_stage else 2))
        if self.language_stage:
            self.lang_idm_head = TokenHead(3 * feat_dim, feat_dim, language_tokens, code_dim)
            # same kind as the main quantiser; FSQ levels are re-derived for the smaller codebook
            lang_q = {k: v for k, v in (quantizer or {}).items() if k != "levels"}
            self.lang_quantizer = build_quantizer(lang_q, code_dim, language_codebook_size)
            self.lang_cond = GridConditioner(language_tokens * code_dim, cond_channels)
            self.text = InstructionEmbedding(text_dim)
            self.text_cond = GridConditioner(text_dim, cond_channels)

    # -- features ---------------------------------------------------------------------------------
    def _online(self, x):
        return channel_layernorm(self.encoder(x))

    @torch.no_grad()
    def _target(self, x):
        enc = self.target_encoder if self.target_encoder is not None else self.encoder
        return channel_layernorm(enc(x))

    def _pair(self, f_t, f_tk):
        return torch.cat([f_t, f_tk, f_tk - f_t], 1)

    def _tokens(self, x_t, x_tk):
        return self.idm_head(self._pair(self._online(x_t), self._online(x_tk)))

    def _lang_codes(self, f_t, f_tk, update: bool):
        """Task-irrelevant first-stage codes; frozen (eval quantiser, no gradient) once in stage 2."""
        z = self.lang_idm_head(self._pair(f_t, f_tk))
        if update:
            return self.lang_quantizer(z)
        was = self.lang_quantizer.training
        self.lang_quantizer.eval()
        with torch.no_grad():
            q, idx, _ = self.lang_quantizer(z)
        self.lang_quantizer.train(was)
        return q, idx, z.new_zeros(())

    def _decode_features(self, f_t, x_t, cond):
        return self._target(x_t) + self.decoder(torch.cat([f_t, cond], 1))

    def _predict(self, x_t, q, x_tk=None):
        f_t = self._online(x_t)
        cond = self.cond(q)
        if self.language_stage and x_tk is not None:
            cond = cond + self.lang_cond(self._lang_codes(f_t, self._online(x_tk), update=False)[0])
        return self._decode_features(f_t, x_t, cond)

    def set_stage(self, stage: int) -> None:
        """Switch to stage 2: freeze the first-stage (task-irrelevant) codebook and its head."""
        if stage not in (1, 2) or (stage == 1 and not self.language_stage):
            raise ValueError(f"stage must be 2, or 1 with language_stage=True; got {stage}")
        self.stage.fill_(stage)
        if stage == 2 and self.language_stage:
            for m in (self.lang_idm_head, self.lang_quantizer, self.text, self.text_cond):
                m.requires_grad_(False)

    def losses(self, v_t, v_tk, instruction=None):
        x_t, x_tk = self._inputs(v_t, v_tk)
        f_t, f_tk = self._online(x_t), self._online(x_tk)
        out = {}
        if int(self.stage) == 1:
            if instruction is None:
                raise ValueError("FeatureLAM stage 1 (language_stage) needs the batch's 'instruction' list")
            q_l, idx, q_loss = self._lang_codes(f_t, f_tk, update=True)
            cond = self.lang_cond(q_l) + self.text_cond(self.text(list(instruction)))
        else:
            q, idx, q_loss = self.quantizer(self.idm_head(self._pair(f_t, f_tk)))
            cond = self.cond(q)
            if self.language_stage:
                cond = cond + self.lang_cond(self._lang_codes(f_t, f_tk, update=False)[0])
        recon = F.mse_loss(self._decode_features(f_t, x_t, cond), self._target(x_tk))
        loss = recon + q_loss
        if self.anchor is not None:
            small = F.adaptive_avg_pool2d(x_t, self.anchor_size) if self.anchor_size != self.image_size else x_t
            anchor = F.mse_loss(self.anchor(f_t), small)
            loss = loss + self.anchor_weight * anchor
            out["anchor"] = anchor.detach()
        k = self.codebook_size if int(self.stage) == 2 else self.lang_quantizer.codebook_size
        out.update(loss=loss, recon=recon.detach(), quant=q_loss.detach(), indices=idx, codebook_size=k)
        return out

    @torch.no_grad()
    def after_optimizer_step(self) -> None:
        if self.target_encoder is None:
            return
        for p_t, p in zip(self.target_encoder.parameters(), self.encoder.parameters()):
            p_t.lerp_(p.detach(), 1.0 - self.ema_decay)
        for b_t, b in zip(self.target_encoder.buffers(), self.encoder.buffers()):
            b_t.copy_(b)


LAM_CLASSES = {"PixelLAM": PixelLAM, "FeatureLAM": FeatureLAM}
