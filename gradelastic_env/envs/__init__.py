"""The GradElastic environments."""
