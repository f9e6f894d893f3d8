"""docs/state_machine.md is generated from fsm.TABLE (cosim.docgen) and must match it exactly."""

from __future__ import annotations

import dataclasses
import re

from cosim import docgen
from cosim.control import fsm
from cosim.control.modes import Mode


def _doc() -> str:
    assert docgen.STATE_MACHINE_MD.exists(), "run: python -m cosim.docgen"
    return docgen.STATE_MACHINE_MD.read_text(encoding="utf-8")


def test_state_machine_md_is_exactly_the_generated_text():
    # byte for byte: a row, guard, priority or note changed in TABLE without
    # regenerating (python -m cosim.docgen) fails here
    assert _doc() == docgen.state_machine_md()
    assert docgen.main(["--check"]) == 0


def test_doc_holds_the_diagram_and_the_table_of_the_table():
    doc = _doc()
    blocks = re.findall(r"```mermaid\n(.*?)\n```", doc, flags=re.S)
    assert blocks == [fsm.to_mermaid()]
    assert fsm.to_markdown() in doc
    assert fsm.predicates_markdown() in doc
    # one markdown row and one diagram edge (per source) for every transition
    md_rows = [ln for ln in doc.splitlines() if re.match(r"\| \d+ \|", ln)]
    assert len(md_rows) == len(fsm.TABLE)
    edges = [ln for ln in blocks[0].splitlines() if "-->" in ln and "[*]" not in ln]
    n_edges = sum(1 if r.src in (fsm.ON, fsm.ACTIVE) else len(r.src) for r in fsm.TABLE)
    assert len(edges) == n_edges
    for m in Mode:
        assert re.search(rf"\b{m.label}\b", blocks[0]), m


def test_generator_follows_the_table():
    # the check can fail: a changed table gives a different document
    t = list(fsm.TABLE)
    t[0] = dataclasses.replace(t[0], guard="!set & !fault")
    assert fsm.to_markdown(tuple(t)) != fsm.to_markdown()
    assert fsm.to_mermaid(tuple(t)) != fsm.to_mermaid()
    assert "not set and not fault" in fsm.to_mermaid(tuple(t))


def test_controller_md_table2_block_is_generated():
    # docs/controller.md is hand-written except the Table 2 interpretations, which come from
    # the rows' note fields: every row, with its paper row ID, exactly as generated
    text = docgen.CONTROLLER_MD.read_text(encoding="utf-8")
    block = docgen.generated_block(text)
    assert block == docgen.table2_md()
    for r in fsm.TABLE:
        assert f"| {r.paper} | {fsm._src_name(r.src)} | {r.dst.label} | `{r.guard}` | {r.note} |" in block
        assert r.note, f"row {r.priority} ({r.paper}) has no interpretation note"
    # with_block round-trips and replaces only the block
    assert docgen.with_block(text, docgen.table2_md()) == text
    assert docgen.generated_block(docgen.with_block(text, "x")) == "x"


def test_results_and_scenario_docs_hold_the_generated_blocks():
    # docs/results.md lists exactly cosim.layout.COLUMNS, docs/scenarios.md exactly SCHEMA's keys
    from cosim.layout import COLUMN_NAMES

    for path, name, gen in docgen.blocks():
        block = docgen.generated_block(path.read_text(encoding="utf-8"), name)
        assert block == gen(), f"{path} is stale: run python -m cosim.docgen"
    cols = docgen.generated_block(docgen.RESULTS_MD.read_text(encoding="utf-8"), "columns")
    assert [ln.split("`")[1] for ln in cols.splitlines()[2:]] == list(COLUMN_NAMES)
    keys = docgen.generated_block(docgen.SCENARIOS_MD.read_text(encoding="utf-8"), "keys")
    for k in ("`scenario.duration`", "`hosts.set_speed`", "`cut_in[].leave_at`", "`variants.NAME.controller`"):
        assert k in keys
