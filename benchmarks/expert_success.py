"""The scripted experts through the evaluation runner: checks the runner itself (goal >= 90 %).

    python benchmarks/expert_success.py [--suite single_arm] [--trials 10] [--workers 1]
"""

import argparse

from uvt.eval import run

if __name__ == "__main__":  # the runner spawns workers, which re-import this file
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="single_arm")
    ap.add_argument("--trials", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    res = run("expert", args.suite, args.trials, seed=1000, workers=args.workers, progress=True)
    print(res.to_markdown())
