"""Parts shared by the method families: backbones, heads, training buffer, trainer, pose solver, ensembles."""
