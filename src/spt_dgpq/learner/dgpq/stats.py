"""SPT-DGPQ's training counters: the shared ones plus DGPQ's update counts (Algorithm 1)."""

from __future__ import annotations

from dataclasses import dataclass

from spt_dgpq.learner.common.stats import LearnerStats

__all__ = ["TrainingStats"]


@dataclass
class TrainingStats(LearnerStats):
    """Counters of an SPT-DGPQ run (all cumulative).

    ``gp_updates`` counts GP updates (variance above ``sigma_tol**2``), ``attempted_updates``
    the updates that made the variance cross the threshold, ``successful_updates`` those that
    changed the table (each followed by a GP reset, ``resets``).
    """

    gp_updates: int = 0
    attempted_updates: int = 0
    successful_updates: int = 0
    resets: int = 0

    def _train_columns(self) -> dict[str, float | int]:
        return {
            "train/gp_updates": self.gp_updates,
            "train/attempted_updates": self.attempted_updates,
            "train/successful_updates": self.successful_updates,
            "train/resets": self.resets,
        }
