"""What is computed from runs: comparisons, the force bound, plots, model-to-model validation."""
