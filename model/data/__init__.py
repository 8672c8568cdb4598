"""Data: the procedural corpus (corpus/), the loaders of real data (loaders/: the InterHuman layout, BVH),
stick-figure previews, and their commands (cli.py: corpus, preview)."""
