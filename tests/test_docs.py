"""Docs generated from the code stay equal to what the code generates now."""
from service.settings import Settings
from tools.settings_table import DOC, settings_doc


def test_the_settings_doc_is_the_generated_table():
    assert DOC.read_text() == settings_doc(), "docs/settings.md is stale: run python tools/settings_table.py"


def test_every_setting_is_documented_with_its_variable():
    text = DOC.read_text()
    for name, field in Settings.model_fields.items():
        assert field.description and f"`FREEMOTION_{name.upper()}`" in text, name
