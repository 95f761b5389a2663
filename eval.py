"""Standalone rollout evaluation of a saved checkpoint (Hydra):

    python eval.py ckpt_path=outputs/<run>/policy.ckpt eval=standard|perturbed|smoke [eval.trials_per_task=...]
    python eval.py policy=remote host=127.0.0.1 port=8000 eval=...   # a policy served by `python -m uvt.serve`

Loads the policy with ``uvt.policy.build.load_policy`` and writes the results table (Markdown + CSV)
and the videos under ``output_dir``. See docs/evaluation.md.
"""

import hydra
from omegaconf import DictConfig

from uvt.core.config import to_plain


@hydra.main(version_base="1.3", config_path="conf", config_name="eval_main")
def main(cfg: DictConfig) -> None:
    import logging

    from uvt.eval.runner import evaluate_checkpoint

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    eval_cfg = to_plain(cfg.eval)
    if not eval_cfg.get("enabled", True):
        raise SystemExit("eval=none disables evaluation; pick eval=standard, perturbed or smoke")
    if cfg.policy == "remote":
        from uvt.serve.client import evaluate_remote

        res = evaluate_remote(cfg.host, cfg.port, eval_cfg, cfg.output_dir)
    elif cfg.policy == "checkpoint":
        res = evaluate_checkpoint(cfg.ckpt_path, eval_cfg, cfg.output_dir, device=cfg.device)
    else:
        raise SystemExit(f"policy must be 'checkpoint' (ckpt_path=...) or 'remote' (host=... port=...), "
                         f"got {cfg.policy!r}")
    print(res.to_markdown(), end="")
    print(f"results written to {cfg.output_dir}")


if __name__ == "__main__":
    main()
