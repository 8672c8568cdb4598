"""Evaluation: the contrastive evaluator (torch), the metrics, the probes and motion goals, and
`freemotion eval`'s scoring of a bundle as served."""
