"""Compare learners on one task against the exact optimum (``spt-dgpq compare``).

:mod:`~spt_dgpq.studies.compare.config` (methods, settings, runs),
:mod:`~spt_dgpq.studies.compare.runner` (plan, pool, report),
:mod:`~spt_dgpq.studies.compare.oracle` (the cached oracle),
:mod:`~spt_dgpq.studies.compare.table` (the table) and
:mod:`~spt_dgpq.studies.compare.certified` (``--certify``: a certificate of every run).
"""
