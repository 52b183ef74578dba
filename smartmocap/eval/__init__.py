"""Evaluation: alignment and error metrics (the paper's metrics build on these)."""
