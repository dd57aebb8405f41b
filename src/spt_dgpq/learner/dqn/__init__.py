"""The Stable-Baselines3 DQN peer (optional ``[peers]`` extra, imported lazily).

:mod:`~spt_dgpq.learner.dqn.peer`: :func:`train_dqn`, :class:`DQNPolicy`, :class:`DQNPeer`.
"""
