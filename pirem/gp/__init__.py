"""Gaussian processes: exact and FITC, moment matching (thesis 2.2-2.3)."""
