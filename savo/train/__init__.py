"""Training: shard dataset, networks, losses, ablation presets and the training loop."""
