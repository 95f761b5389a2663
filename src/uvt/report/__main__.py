"""CLI: ``python -m uvt.report <multirun or run dirs...> [--out DIR]`` (docs/report.md)."""

import argparse
import shlex
import sys

from uvt.report.build import build_report
from uvt.report.runs import DEFAULT_IGNORE, ReportError


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    p = argparse.ArgumentParser(
        prog="python -m uvt.report",
        description="Tables (Markdown + CSV, laid out like the paper's Tables I and III) and success-vs-step "
                    "plots of the runs in and below the given directories: success mean and 95 % CI over seeds "
                    "per task and suite at each evaluated training step, plus every missing or unfinished run.")
    p.add_argument("dirs", nargs="+", help="run directories, sweep roots (outputs/sweeps/<name>) or folders of them")
    p.add_argument("--out", default=None, help="output directory (default: <first dir>/report)")
    p.add_argument("--ignore", action="append", default=[], metavar="KEY",
                   help="a config key (dotted, prefix match) that must not split methods, e.g. policy.max_steps; "
                        f"repeatable. Always ignored: {', '.join(DEFAULT_IGNORE)}")
    p.add_argument("--finished-only", action="store_true",
                   help="use only runs that finished (metrics.json, status not running/failed); by default the "
                        "evaluations an unfinished run already wrote are used (and the run is listed)")
    p.add_argument("--strict", action="store_true", help="exit with status 1 when anything is missing or unfinished")
    args = p.parse_args(argv)
    from rich.console import Console

    err = Console(stderr=True, highlight=False, soft_wrap=True)
    try:
        rep = build_report(args.dirs, args.out, ignore=tuple(args.ignore), finished_only=args.finished_only,
                           command="python -m uvt.report " + shlex.join(argv), progress=err.is_terminal)
    except ReportError as e:
        err.print(f"[bold red]error:[/] {e}")
        return 2
    n = len(rep.issues)
    err.print(f"{len(rep.runs)} run(s) ({sum(r.state == 'done' for r in rep.runs)} done), {len(rep.methods)} "
              f"method(s), {n} missing/unfinished entr{'y' if n == 1 else 'ies'}")
    for i in rep.issues[:20]:
        err.print(f"  [yellow]missing[/] {i.where}: {i.why}")
    if n > 20:
        err.print(f"  ... and {n - 20} more (report.md, missing.csv)")
    err.print(f"wrote {rep.files['report']}\n" + "\n".join(f"      {p}" for k, p in rep.files.items() if k != "report"))
    return 1 if args.strict and rep.issues else 0


if __name__ == "__main__":
    sys.exit(main())
