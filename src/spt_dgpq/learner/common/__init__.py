"""What every learner shares: the base class, the save-file container, identity, logging.

Nothing here imports a learner (Stable-Baselines3's ``common/`` is the model).
"""
