"""The docs stay the truth: the parameter table is the code's, links exist, the README is short."""

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))
DOCS = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_the_parameter_table_is_generated_from_the_specs():
    import readme_params
    from ftc_core.params import SPECS
    text = readme_params.README.read_text()
    assert readme_params.render(text) == text, "run tools/readme_params.py"
    for s in SPECS:                                 # every parameter named, none left out
        assert f"`{s.name}`" in text, s.name


def test_links_point_inside_the_repository():
    for doc in DOCS:
        text = doc.read_text()
        for target in re.findall(r"\]\(([^)#]+)\)", text):
            if "://" not in target:
                assert (doc.parent / target).exists(), f"{doc.name}: {target}"
        assert "../shared" not in text, doc.name
    assert (ROOT / "LICENSE").read_text().lstrip().startswith("Apache License")


def test_the_readme_is_for_a_user():
    """Short, with the two set-up commands, every docs file indexed, no dates."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300
    assert "make demo" in text and "make test" in text
    for doc in (ROOT / "docs").glob("*.md"):
        assert f"(docs/{doc.name})" in text, doc.name
    assert not re.search(r"20[0-9]{2}-[01][0-9]-[0-3][0-9]", text)


def test_the_readmes_campaign_table_is_the_committed_results():
    import campaign_table
    text = (ROOT / "README.md").read_text()
    assert campaign_table.seeds(), "no committed campaign results"
    assert campaign_table.render(text) == text, "run tools/campaign_table.py"
    results = campaign_table.RESULTS_MD.read_text()
    assert campaign_table.render_results(results) == results, "run tools/campaign_table.py"
    for seed, records in campaign_table.seeds().items():
        assert len(records) == 340, seed                 # the whole spec, every row
        assert (campaign_table.RESULTS / f"robustness-seed{seed}.md").exists()


def _table_cells(lines) -> dict:
    cells = {}
    for line in lines:
        parts = [c.strip() for c in line.split(" | ")]
        if len(parts) >= 2 and not set(parts[0]) <= {"-", "+"}:
            cells[parts[0]] = parts[1]
    return cells


def test_the_readmes_quick_start_output_is_what_the_code_computes(paper_run):
    """The demo's table in the README, row by row, against the paper run computed now (the
    lockstep run over DDS equals it to 1e-9; rows at round-off level are not compared)."""
    from ftc_core.cli import result_table
    text = (ROOT / "README.md").read_text()
    block = text.split("$ make demo\n", 1)[1].split("```", 1)[0].splitlines()
    readme = _table_cells(block)
    now = _table_cells(result_table(paper_run.result).splitlines())
    for row in ("fault", "detected", "q^d [rad]", "a2bar/a3bar", "qB_offset [rad]",
                "identified on line", "|qA - qA^d| at T1 [rad]", "phase-2 law / driver",
                "landed at [s] / cycles", "peak |tau| [N m]", "converged (t_f sample)"):
        assert readme[row] == now[row], (row, readme[row], now[row])
    assert readme["recovered (parked 3 s)"].startswith("True") and \
        now["recovered (parked 3 s)"].startswith("True")
