"""The README stays the truth: its parameter table is the code's, its links exist."""

import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))


def test_readme_parameter_table_is_generated_from_the_specs():
    import readme_params
    from ftc_core.params import SPECS
    text = (ROOT / "README.md").read_text()
    assert readme_params.render(text) == text, "run tools/readme_params.py"
    for s in SPECS:                                 # every parameter named, none left out
        assert f"`{s.name}`" in text, s.name


def test_readme_links_point_inside_the_repository():
    text = (ROOT / "README.md").read_text()
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        if "://" not in target:
            assert (ROOT / target).exists(), target
    assert "../shared" not in text
    assert (ROOT / "LICENSE").read_text().lstrip().startswith("Apache License")
