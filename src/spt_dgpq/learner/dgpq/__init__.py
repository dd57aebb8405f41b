"""SPT-DGPQ, the paper's method: Delayed GP Q-learning with the PAC time-optimal reward.

Bottom-up: :mod:`~spt_dgpq.learner.dgpq.config` (:class:`DGPQConfig`, per-benchmark defaults),
:mod:`~spt_dgpq.learner.dgpq.gp` (sparse online GP), :mod:`~spt_dgpq.learner.dgpq.kernels`
(compiled inner loops of the tables), :mod:`~spt_dgpq.learner.dgpq.qtable` (the optimistic
Lipschitz table, its checks in :mod:`~spt_dgpq.learner.dgpq.tablechecks`),
:mod:`~spt_dgpq.learner.dgpq.lower` (the pessimistic one),
:mod:`~spt_dgpq.learner.dgpq.persist` (save format) and
:mod:`~spt_dgpq.learner.dgpq.agent` (:class:`SPTDGPQ`).
"""
