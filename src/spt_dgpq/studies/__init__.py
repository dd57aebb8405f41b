"""Studies built on the run core (:mod:`spt_dgpq.pipeline`): many runs and their reports.

:mod:`~spt_dgpq.studies.sweep` (grids over configs), :mod:`~spt_dgpq.studies.reproduce`
(the paper's Table II), :mod:`~spt_dgpq.studies.compare` (learners against the exact optimum
on one task), :mod:`~spt_dgpq.studies.casestudy` (the paper's case study),
:mod:`~spt_dgpq.studies.oracle_run` (oracle runs), :mod:`~spt_dgpq.studies.oracle_cache`
(optima of given starts, cached), :mod:`~spt_dgpq.studies.certify` (certificates of a
deployed controller) and :mod:`~spt_dgpq.studies.demo`.
"""
