"""Docs generated from the code stay equal to what the code generates now."""

from service.settings import Settings
from tools.settings_table import DOC, settings_doc


def test_the_settings_doc_is_the_generated_table():
    assert DOC.read_text() == settings_doc(), "docs/settings.md is stale: run python tools/settings_table.py"


def test_every_setting_is_documented_with_its_variable():
    text = DOC.read_text()
    for name, field in Settings.model_fields.items():
        assert field.description and f"`FREEMOTION_{name.upper()}`" in text, name


def test_the_readme_shows_the_shipped_bundles_own_figures():
    from tools.readme_figures import README, figures_table, with_figures

    readme = README.read_text()
    stale = "README.md's figures are stale: run python tools/readme_figures.py"
    assert with_figures(readme, figures_table()) == readme, stale


def test_the_readme_is_a_guide_with_a_request_early():
    from tools.readme_figures import README

    lines = README.read_text().splitlines()
    assert len(lines) <= 300 and any(line.startswith("curl ") for line in lines[:80])
