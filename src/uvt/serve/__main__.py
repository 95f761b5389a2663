"""``python -m uvt.serve ckpt_path=PATH [port=8000] [host=127.0.0.1] [keys.state=...]`` (conf/serve.yaml).

Loads the checkpoint with ``uvt.policy.load_policy`` and serves it until Ctrl-C. docs/serving.md.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from uvt.core.config import to_plain

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="serve")
def main(cfg: DictConfig) -> None:
    import logging

    logging.getLogger("websockets").setLevel(logging.WARNING)   # not one line per connection and health check
    if cfg.num_threads is not None:
        import torch

        torch.set_num_threads(int(cfg.num_threads))
    from uvt.serve.server import serve_checkpoint

    c = to_plain(cfg)
    server = serve_checkpoint(c["ckpt_path"], device=c["device"], host=c["host"], port=c["port"],
                              cameras=c["cameras"], keys=c["keys"], default_prompt=c["default_prompt"],
                              instructions=c["instructions"], max_queue=c["max_queue"], max_batch=c["max_batch"],
                              merge_requests=c["merge_requests"], max_message_mb=c["max_message_mb"])
    m = server.metadata
    # the address (with the bound port when port=0) is logged once the socket is open
    print(f"uvt policy server: {m['policy']['name']} | actions {m['action_chunk']} x {m['action_dim']} | "
          f"images {m['image_size']} {m['cameras']} | state {m['state_dim']} | keys {m['keys']}", flush=True)
    server.serve_forever()


if __name__ == "__main__":
    main()
