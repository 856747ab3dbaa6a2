"""Targets, metrics, evaluation of policies, reports, figures, the oracle, videos, the paper's results."""
