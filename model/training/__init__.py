"""Training (torch): the network, its losses, the stages of `freemotion train` and their checkpoints."""
