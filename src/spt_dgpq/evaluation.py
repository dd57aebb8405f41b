"""Deprecated alias of :mod:`spt_dgpq.analysis.evaluation` (moved in 0.2.0); import from there."""

from spt_dgpq.analysis.evaluation import EpisodeRecord, EvaluationResult, Policy, evaluate

__all__ = ["EpisodeRecord", "EvaluationResult", "Policy", "evaluate"]
