"""Unit tier: the generated documents match the declarations they are generated from."""

from __future__ import annotations

from pathlib import Path

from autopilot.config import load_autopilot_config
from autopilot.config.reference import reference_markdown
from autopilot.config.schema import PARAM
from autopilot.links.gcs.params import PARAMS, markdown_table

DOCS = Path(__file__).resolve().parents[2] / "docs"


def test_config_reference_is_up_to_date():
    text = (DOCS / "config.md").read_text(encoding="utf-8")
    assert text == reference_markdown(), \
        "docs/config.md is out of date: regenerate it with `python -m autopilot.config.reference > docs/config.md`"


def test_config_reference_lists_every_key_once_per_table():
    text = reference_markdown()
    for p in PARAM.values():
        section = text.split(f"## `[{p.key.rpartition('.')[0]}]`", 1)[1].split("\n## ", 1)[0]
        assert section.count(f"| `{p.name}` |") == 1, f"{p.key} is not listed once under its table"


def test_gcs_parameter_table_is_up_to_date():
    doc = (DOCS / "gcs.md").read_text(encoding="utf-8")
    table = markdown_table(load_autopilot_config())
    assert table in doc, "docs/gcs.md's parameter table is out of date: regenerate it with " \
                         "`python -m autopilot.links.gcs.params`"
    assert len(table.splitlines()) == len(PARAMS) + 2
