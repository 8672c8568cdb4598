"""Procedural, license-clean multi-person motion corpus with text (numpy only)."""
