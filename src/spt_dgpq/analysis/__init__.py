"""Analysis of policies and tasks: evaluation metrics, rollouts, figures and the exact oracle.

Modules: :mod:`~spt_dgpq.analysis.evaluation` (the paper's four metrics),
:mod:`~spt_dgpq.analysis.rollouts` (a random policy and full-horizon greedy rollouts),
:mod:`~spt_dgpq.analysis.plots` (learning curves and trajectories),
:mod:`~spt_dgpq.analysis.taskplots` (state-space figures: trajectories by outcome, optimal vs
learned, gap maps; :mod:`~spt_dgpq.analysis.gapmap`) and
:mod:`~spt_dgpq.oracle` (exact minimum reach times).
"""
