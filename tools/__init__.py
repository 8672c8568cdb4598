"""Measurement and maintenance tools, run from a checkout (`python -m tools`, `python tools/NAME.py`);
not part of the installed package."""
