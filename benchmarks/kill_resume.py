"""Issue 26's check at toy size: a smoke policy run SIGKILLed mid-way and resumed, against the same run
uninterrupted. Prints both runs' final validation metrics and whether they are identical.

    python benchmarks/kill_resume.py --work /tmp/kill_resume --kill-at 45 \\
        policy.max_steps=60 policy.ckpt_every=20 policy.val_every=30
    python benchmarks/kill_resume.py --root <another checkout> ...     # e.g. the code before a change

``--root``: the checkout whose ``train.py`` and ``src/`` run (default: this one). The upstream stages
are built once into ``<work>/cache``; ``ref`` runs straight through; ``kill`` is stopped (SIGSTOP)
as soon as its log-line progress shows step ``--kill-at`` or later, SIGKILLed with its process group,
and run again with the same command (it resumes from its last checkpoint).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--kill-at", type=int, required=True)
    ap.add_argument("overrides", nargs="*")
    a = ap.parse_args()
    work = a.work.resolve()
    work.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(a.root / "src"), "UVT_CACHE": str(work / "cache"), "PYTHONUNBUFFERED": "1"}
    base = [sys.executable, str(a.root / "train.py"), f"paths.output_dir={work / 'out'}", "+experiment=smoke",
            "num_threads=1"]
    policy = [*base, "eval=none", "logger.progress=log", "logger.progress_every_n_steps=1", *a.overrides]

    def start(args: list[str], log: Path) -> subprocess.Popen:
        with open(log, "w") as f:
            return subprocess.Popen(args, cwd=work, env=env, stdout=f, stderr=subprocess.STDOUT,
                                    start_new_session=True)

    def finish(args: list[str], log: Path) -> None:
        if start(args, log).wait() != 0:
            sys.exit(f"failed: {' '.join(args)}\n{log.read_text()[-3000:]}")

    finish([*base, "run_until=targets"], work / "upstream.log")
    finish([*policy, "run_name=ref"], work / "ref.log")
    log = work / "kill1.log"
    proc = start([*policy, "run_name=kill"], log)
    while True:
        if proc.poll() is not None:
            sys.exit("the run ended before the kill:\n" + log.read_text()[-3000:])
        os.killpg(proc.pid, signal.SIGSTOP)       # what the check sees is what the kill leaves
        steps = [int(s) for s in re.findall(r"train step (\d+)/", log.read_text())]
        if steps and steps[-1] >= a.kill_at:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
            break
        os.killpg(proc.pid, signal.SIGCONT)
        time.sleep(0.05)
    finish([*policy, "run_name=kill"], work / "kill2.log")
    resumed = [ln for ln in (work / "kill2.log").read_text().splitlines() if "resuming the policy from" in ln]

    def final(name: str) -> dict:
        m = json.loads((work / "out" / name / "metrics.json").read_text())["metrics"]
        return {k: v for k, v in m.items() if k.startswith("policy/val/") or k == "policy/steps"}

    ref, kill = final("ref"), final("kill")
    print(json.dumps({"killed_at_step": steps[-1], "resumed": bool(resumed), "uninterrupted": ref,
                      "killed_and_resumed": kill, "identical": ref == kill}, indent=1))


if __name__ == "__main__":
    main()
