"""uvt.report.render: the one Markdown table helper, and the templates every page is rendered from."""

import fnmatch
import tomllib
from pathlib import Path

import jinja2
import pytest

from uvt.report.render import ENV, WIDE, table

ROOT = Path(__file__).resolve().parents[2]


def test_a_value_the_template_is_not_given_fails_the_render():
    with pytest.raises(jinja2.UndefinedError):
        ENV.from_string("{{ rep.runs }}").render()
    with pytest.raises(jinja2.UndefinedError):
        ENV.get_template("report.md.j2").render()


def test_table_pads_a_narrow_table_and_not_a_wide_one():
    narrow = table(["a", "n"], [["x|y", "1"]], [False, True])
    assert narrow == "| a    |   n |\n|:-----|----:|\n| x\\|y |   1 |\n"
    wide = table(["a", "b"], [["x" * WIDE, "1"]], [False, True])
    assert wide == f"| a | b |\n| :--- | ---: |\n| {'x' * WIDE} | 1 |\n"


def test_the_templates_ship_with_the_package():
    globs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]["uvt.report"]
    templates = sorted((ROOT / "src" / "uvt" / "report" / "templates").iterdir())
    assert templates and all(any(fnmatch.fnmatch(f"templates/{t.name}", g) for g in globs) for t in templates)
