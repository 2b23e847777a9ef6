"""Markers to weights, the paper's section 4: stabilisation, per-region preprocessing, the fitted Retargeter."""
