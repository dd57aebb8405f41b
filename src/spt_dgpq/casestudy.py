"""Deprecated alias of :mod:`spt_dgpq.pipeline.casestudy` (moved in 0.2.0); import from there."""

from spt_dgpq.pipeline.casestudy import (
    SETTINGS,
    CaseStudyConfig,
    clopper_pearson,
    run_case_study,
    summary_markdown,
)

__all__ = ["SETTINGS", "CaseStudyConfig", "clopper_pearson", "run_case_study", "summary_markdown"]
