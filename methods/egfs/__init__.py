"""EGFS, EGFS dual, quantile-threshold baselines and ablation variants."""
