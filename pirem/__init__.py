"""pirem: data-efficient model-based RL for non-prehensile manipulation."""
__version__ = "0.1.0"
