"""System identification from recorded experiments (`data`: Experiment, Signal)."""
