"""Deprecated alias of :mod:`spt_dgpq.learner.gp` (moved in 0.2.0); import from there."""

from spt_dgpq.learner.gp import PriorMean, RBFKernel, SparseOnlineGP, StateDict

__all__ = ["PriorMean", "RBFKernel", "SparseOnlineGP", "StateDict"]
