"""SB3 training and evaluation scripts for the GradElastic environments."""
