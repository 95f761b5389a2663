"""Write local save_pretrained directories of the real backbones (random weights, published shapes)
and an offline BPE tokenizer trained on every suite's instructions (docs/scaleout.md#real-size).

    python scripts/make_real_size_dirs.py --out /models                 # the three, at published depth
    python scripts/make_real_size_dirs.py --out /tmp/m --layers 2       # full widths, 2 layers (what CI runs)

Writes <out>/paligemma-3b-pt-224, <out>/qwen2.5-0.5b, <out>/siglip-base-patch16-224. Point the
backbones at them: backbone=paligemma backbone.pretrained_path=<out>/paligemma-3b-pt-224, or
backbone=qwen25_0p5b backbone.lm_path=<out>/qwen2.5-0.5b backbone.vision_path=<out>/siglip-base-patch16-224.
A directory that already holds a config.json is kept unless --overwrite.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# Bytes per parameter while a model is built in the saved dtype (the memory check runs before any allocation).
BYTES = {"bfloat16": 2, "float32": 4}


def suite_instructions() -> tuple[list[str], list[str]]:
    """Every instruction and paraphrase of the registered suites; the suites that could not load."""
    from uvt.sim.tasks import get_suite, suite_names

    texts, missing = [], []
    for suite in suite_names():
        try:
            texts += [s for spec in get_suite(suite) for s in spec.instructions]
        except ImportError as e:   # LIBERO's optional install absent: its instructions are left out, said below
            missing.append(f"{suite} ({e})")
    return sorted(set(texts)), missing


def available_gib() -> float:
    import psutil

    return psutil.virtual_memory().available / 2**30


def main(argv: list[str] | None = None) -> int:
    from uvt.policy.backbones.offline_dirs import count_parameters, write_model_dir
    from uvt.policy.backbones.published import MODELS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, type=Path, help="parent directory of the model directories")
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--layers", type=int, default=None, help="reduced depth (full widths); default: published")
    ap.add_argument("--dtype", default="bfloat16", choices=sorted(BYTES), help="dtype of the saved weights")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--tokenizer-vocab", type=int, default=2048,
                    help="BPE vocabulary target (a small corpus stops it earlier)")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)

    instructions, missing = suite_instructions()
    print(f"tokenizer corpus: {len(instructions)} instruction strings"
          + (f"; suites left out: {'; '.join(missing)}" if missing else ""))
    for name in args.models:
        out = args.out / name
        if (out / "config.json").is_file() and not args.overwrite:
            print(f"{out}: kept (has config.json; --overwrite rebuilds it)")
            continue
        # 1.2: the save's transient copies on top of the weights.
        need = count_parameters(name, args.layers) * BYTES[args.dtype] * 1.2 / 2**30
        if available_gib() < need:
            print(f"{name}: needs about {need:.1f} GiB free to build, {available_gib():.1f} GiB available; "
                  f"not written", file=sys.stderr)
            return 2
        info = write_model_dir(name, out, instructions=instructions, layers=args.layers, dtype=args.dtype,
                               seed=args.seed, tokenizer_vocab=args.tokenizer_vocab)
        print(f"{out}: {json.dumps(info)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
