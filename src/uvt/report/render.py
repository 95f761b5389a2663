"""The one renderer of report.md and the results page: jinja2 templates (``templates/*.j2``), and the one
Markdown table helper they call (pandas ``to_markdown``, which renders through tabulate)."""

from __future__ import annotations

from collections.abc import Sequence

import jinja2
import pandas as pd

WIDE = 120            # a table wider than this (characters) is written without column padding


def table(header: Sequence[str], body: Sequence[Sequence], right: Sequence[bool] | None = None) -> str:
    """A pipe table; ``right``: which columns are right-aligned (numbers)."""
    right = right or [False] * len(header)
    df = pd.DataFrame([[str(c).replace("|", "\\|") for c in row] for row in body], columns=list(header))
    md = df.to_markdown(index=False, disable_numparse=True, colalign=["right" if r else "left" for r in right])
    if max(map(len, md.splitlines())) <= WIDE:
        return md + "\n"
    # too wide to read raw whatever its padding: unpadded cells (the same table once rendered)
    rule = ["---:" if r else ":---" for r in right]
    return "\n".join("| " + " | ".join(map(str, row)) + " |" for row in [list(df.columns), rule, *df.values]) + "\n"


def hms(seconds: float) -> str:
    m, s = divmod(int(round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min" if h else f"{m} min {s:02d} s"


# StrictUndefined: a value the code forgot to pass fails loudly instead of leaving a blank on the page
ENV = jinja2.Environment(loader=jinja2.PackageLoader("uvt.report", "templates"), trim_blocks=True,
                         lstrip_blocks=True, keep_trailing_newline=True, undefined=jinja2.StrictUndefined)
ENV.globals.update(table=table, hms=hms)
ENV.filters["code"] = lambda xs: [f"`{x}`" for x in xs]
ENV.filters["pct"] = lambda x, d=1: f"{100 * x:.{d}f}"


def render(name: str, **context) -> str:
    return ENV.get_template(name).render(**context)
