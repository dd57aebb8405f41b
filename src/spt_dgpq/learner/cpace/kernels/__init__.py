"""SPT-CPACE's compiled kernels over one set of sample buffers.

:mod:`~spt_dgpq.learner.cpace.kernels.grid` (the buffer layout and the hash grid),
:mod:`~spt_dgpq.learner.cpace.kernels.values` (caps, backups, prioritised sweeping),
:mod:`~spt_dgpq.learner.cpace.kernels.shield` (the one-step-model shield),
:mod:`~spt_dgpq.learner.cpace.kernels.reach` (robust reach depths) and
:mod:`~spt_dgpq.learner.cpace.kernels.sweep` (the entry points the agent calls: insertion,
queries, refresh, drain).
"""
