"""SPT-CPACE, the library's default learner: the optimistic Lipschitz fixed point over samples.

Bottom-up: :mod:`~spt_dgpq.learner.cpace.config` (:class:`CPaceConfig`, derived settings),
:mod:`~spt_dgpq.learner.cpace.kernels` (the compiled grid, values, sweep, reach and shield),
:mod:`~spt_dgpq.learner.cpace.state` (buffers, statistics, warm-up),
:mod:`~spt_dgpq.learner.cpace.deploy` (the deployed policy), :mod:`~spt_dgpq.learner.cpace.persist`
(save format) and :mod:`~spt_dgpq.learner.cpace.agent` (:class:`SPTCPace`).
"""
