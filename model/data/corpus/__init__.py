"""Procedural, license-clean multi-person motion corpus with text (numpy only).

The kinds of gaits, handling, postures and partners live in modules of their own, built on the blocks
of actions and interactions; importing one registers its kinds in actions.ACTIONS / SINGLE, phrasing
and interactions.PAIRS. They are imported here, with the package, so that every registry is complete
whichever corpus module is imported first (and actions and interactions need not import what builds
on them).
"""
from model.data.corpus import gaits, handling, partners, postures  # noqa: F401
