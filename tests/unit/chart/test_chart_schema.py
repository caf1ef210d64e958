"""The shipped RelaxNG schema and the structure table agree on which charts are well formed."""

from __future__ import annotations

from pathlib import Path

import pytest
from lxml import etree

from slamrt.chart import check_chart
from slamrt.chart.diagnostics import Report
from slamrt.chart.structure import SCHEMA_PATH, check_structure
from slamrt.chart.xmlread import SourceMap
from tests.paths import PROJECT_ROOT, TEST_CHARTS

CHARTS = TEST_CHARTS
ROOT = PROJECT_ROOT
NOT_XML = {
    "empty",
    "whitespace_only",
    "random_bytes",
    "malformed_xml",
    "entity_bomb",
    "external_entity",
}
# structure errors the schema finds; the loader reports the last three as meaning errors
SCHEMA_INVALID = {
    "call_outside_action",
    "call_unknown_attribute",
    "call_without_op",
    "slam_unknown_element",
    "slam_unknown_attribute",
    "scxml_unknown_attribute",
    "scxml_misspelt_element",
    "script_untrusted",
    "datamodel_untrusted",
    "assign_untrusted",
    "log_expr_untrusted",
    "invoke_untrusted",
    "wrong_root",
    "foreign_namespace_action",
    "raise_without_event",
    "final_with_children",
    "initial_two_transitions",
    "duplicate_id",
    "send_bad_delay",
    "action_bad_form",
}


@pytest.fixture(scope="module")
def schema() -> etree.RelaxNG:
    return etree.RelaxNG(etree.parse(str(SCHEMA_PATH)))


def _xml_charts() -> list[Path]:
    charts = sorted((CHARTS / "valid").glob("*.scxml")) + sorted(
        (ROOT / "statecharts").glob("**/*.scxml")
    )
    return charts + [
        p for p in sorted((CHARTS / "invalid").glob("*.scxml")) if p.stem not in NOT_XML
    ]


def test_schema_is_shipped_in_the_package():
    assert SCHEMA_PATH.is_file()
    assert SCHEMA_PATH.parent.name == "schema"


@pytest.mark.parametrize("path", _xml_charts(), ids=lambda p: f"{p.parent.name}/{p.stem}")
def test_schema_and_table_agree(path: Path, schema: etree.RelaxNG):
    tree = etree.parse(str(path), etree.XMLParser(resolve_entities=False, no_network=True))
    schema_ok = schema.validate(tree)
    assert schema_ok == (path.stem not in SCHEMA_INVALID), schema.error_log.last_error
    if path.stem in SCHEMA_INVALID:
        assert any(d.severity == "error" for d in check_chart(path))
        return
    report = Report(str(path))
    root = tree.getroot()
    check_structure(root, SourceMap(root, path.read_text()), report, trusted=False)
    assert [str(d) for d in report.errors] == []
