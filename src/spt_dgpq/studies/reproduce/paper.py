"""The paper's Table II: methods, benchmark titles and the published numbers."""

from __future__ import annotations

from dataclasses import dataclass

from spt_dgpq._errors import ConfigError
from spt_dgpq.envs.registration import BENCHMARK_IDS

__all__ = [
    "BENCHMARK_TITLES",
    "DEFAULT_METHODS",
    "METHODS",
    "PAPER_TABLE2",
    "MethodInfo",
    "resolve_benchmark",
]


@dataclass(frozen=True)
class MethodInfo:
    """One row of the table.

    Attributes:
        label: Display name.
        algo: The registered learner trained (:mod:`spt_dgpq.learner.registry`):
            ``"spt-dgpq"``, ``"spt-cpace"`` or ``"dqn"``.
        reward: The env's reward (``"spt" | "phi" | "distance"``).
        paper_key: Key of the paper's Table II row, or ``None``.
    """

    label: str
    algo: str
    reward: str
    paper_key: str | None


#: The methods, in table order: the library's default learner SPT-CPACE (not in the paper)
#: first, then the paper's rows (SPT-DGPQ and the two baseline rewards, which train SPT-DGPQ
#: too) and the DQN peer.
METHODS: dict[str, MethodInfo] = {
    "spt-cpace": MethodInfo("SPT-CPACE (default)", "spt-cpace", "spt", None),
    "spt-dgpq": MethodInfo("SPT-DGPQ", "spt-dgpq", "spt", "spt-dgpq"),
    "phi-reward": MethodInfo("φ-reward", "spt-dgpq", "phi", "phi-reward"),
    "d-reward": MethodInfo("d-reward", "spt-dgpq", "distance", "d-reward"),
    "dqn": MethodInfo("DQN (SB3)", "dqn", "spt", None),
}
#: What ``methods=None`` runs: every method, i.e. the default learner, the paper's rows and
#: DQN (``dqn`` only when the ``[peers]`` extra is installed).
DEFAULT_METHODS: tuple[str, ...] = ("spt-cpace", "spt-dgpq", "phi-reward", "d-reward", "dqn")

#: Column-group titles, as in the paper.
BENCHMARK_TITLES: dict[str, str] = {
    "spt_dgpq/DCMotor-v0": "DC Motor Position",
    "spt_dgpq/AircraftPitch-v0": "Aircraft Pitch",
    "spt_dgpq/InvertedPendulum-v0": "Inverted Pendulum",
}

#: The paper's Table II (rates in %, time in steps).
PAPER_TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "spt_dgpq/DCMotor-v0": {
        "phi-reward": {"success": 85.0, "collision": 5.2, "time": 37.06},
        "d-reward": {"success": 72.7, "collision": 3.2, "time": 50.58},
        "spt-dgpq": {"success": 85.2, "collision": 0.9, "time": 36.63},
    },
    "spt_dgpq/AircraftPitch-v0": {
        "phi-reward": {"success": 68.5, "collision": 12.1, "time": 8.20},
        "d-reward": {"success": 69.3, "collision": 9.1, "time": 6.97},
        "spt-dgpq": {"success": 74.7, "collision": 12.2, "time": 4.30},
    },
    "spt_dgpq/InvertedPendulum-v0": {
        "phi-reward": {"success": 90.8, "collision": 0.0, "stable": 15.5, "time": 4.33},
        "d-reward": {"success": 92.3, "collision": 0.0, "stable": 18.3, "time": 3.88},
        "spt-dgpq": {"success": 97.7, "collision": 0.0, "stable": 24.4, "time": 2.89},
    },
}

_ALIASES: dict[str, str] = {
    "dcmotor": "spt_dgpq/DCMotor-v0",
    "motor": "spt_dgpq/DCMotor-v0",
    "dc": "spt_dgpq/DCMotor-v0",
    "aircraftpitch": "spt_dgpq/AircraftPitch-v0",
    "aircraft": "spt_dgpq/AircraftPitch-v0",
    "pitch": "spt_dgpq/AircraftPitch-v0",
    "invertedpendulum": "spt_dgpq/InvertedPendulum-v0",
    "pendulum": "spt_dgpq/InvertedPendulum-v0",
}


def resolve_benchmark(name: str) -> str:
    """A registered benchmark id from an id or a short name.

    Accepts ``spt_dgpq/DCMotor-v0``, ``DCMotor-v0``, ``DCMotor``, ``dc-motor``, ``motor``
    (likewise ``pitch`` / ``aircraft``, ``pendulum``), case-insensitively.

    Raises:
        ConfigError: Unknown name.
    """
    if name in BENCHMARK_IDS:
        return name
    key = name.strip().lower()
    key = key.removeprefix("spt_dgpq/").removesuffix("-v0")
    key = "".join(ch for ch in key if ch.isalnum())
    if key in _ALIASES:
        return _ALIASES[key]
    raise ConfigError(
        f"benchmarks: unknown benchmark {name!r}; use one of {', '.join(BENCHMARK_IDS)} "
        "(or motor, pitch, pendulum)"
    )
