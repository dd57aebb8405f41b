"""``benchmarks/gym_plants.py``: Gymnasium's plants, SPT-CPACE vs SB3 DQN (library and Zoo).

* the table: one line per method (per-seed success, weighted means), then the best known
  reach times with the oracle's status counts (pure, synthetic rows);
* the Zoo's hyperparameters are the published ones at the Zoo's budget, capped below it,
  and valid for the library's peer; Pendulum has no Zoo entry;
* ``--quick`` end to end (the mountain car, one seed, 600 steps, 5 starts; the DQN lines
  only with the ``[peers]`` extra).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

from spt_dgpq.learner.dqn.peer import peers_available, resolve_dqn_hyperparams

ROOT = Path(__file__).resolve().parents[2]


def _load() -> ModuleType:
    if "gym_plants" in sys.modules:
        return sys.modules["gym_plants"]
    spec = importlib.util.spec_from_file_location("gym_plants", ROOT / "benchmarks/gym_plants.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["gym_plants"] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


gp = _load()


def _row(seed: int, success: float, successes: int, mean: float | None) -> dict[str, object]:
    return {
        "seed": seed,
        "success_pct": success,
        "collision_pct": 0.5 * seed,
        "successes": successes,
        "mean_reach_time": mean,
        "time_over_optimum": None,
        "ratio_episodes": 0,
        "time_over_bound": 1.5 if successes else None,
        "bound_episodes": successes,
    }


def test_summarize_method_weights_by_successful_episodes() -> None:
    line = gp.summarize_method("M", 1000, [_row(1, 50.0, 3, 120.0), _row(0, 100.0, 1, 100.0)])
    assert line["seeds"] == [0, 1] and line["success_pct"] == [100.0, 50.0]
    assert line["mean_steps"] == (100.0 + 3 * 120.0) / 4
    assert line["over_best"] == 1.5 and line["collision_pct"] == 0.25
    empty = gp.summarize_method("E", 10, [_row(0, 0.0, 0, None)])
    assert empty["mean_steps"] is None and empty["over_best"] is None


def test_format_table() -> None:
    methods = [
        gp.summarize_method(
            "SPT-CPACE", 40_000, [_row(0, 97.5, 2, 110.0), _row(1, 95.0, 2, 100.0)]
        ),
        gp.summarize_method("Zoo DQN", 120_000, [_row(0, 0.0, 0, None), _row(1, 0.0, 0, None)]),
    ]
    oracle = {
        0: [
            {"status": "approximate", "optimal": 100},
            {"status": "approximate", "optimal": 90},
        ],
        1: [{"status": "unproved", "optimal": None}, {"status": "proved", "optimal": 80}],
    }
    md = gp.format_table("plant (Gym-v0)", methods, oracle, ["a note"])
    lines = md.splitlines()
    assert lines[0] == "## plant (Gym-v0)"
    assert "| method | budget (steps) | success % per seed | collision % |" in lines[2]
    assert "| SPT-CPACE | 40,000 | 97.5 / 95.0 | 0.2 | 105.0 | 1.500 |" in lines
    assert "| Zoo DQN | 120,000 | 0.0 / 0.0 | 0.2 | - | - |" in lines
    best = next(line for line in lines if line.startswith("| best known"))
    assert "1 proved, 2 approximate, 1 unproved, 0 infeasible" in best
    assert "| 100.0 / 50.0 (starts with one) | - | 90.0 | 1.000 |" in best
    assert md.endswith("* a note\n")


def test_zoo_hyperparameters() -> None:
    assert set(gp.ZOO_DQN) == {"mountain_car", "acrobot"}  # Pendulum-v1: no Zoo DQN entry
    steps, published = gp.ZOO_DQN["mountain_car"]
    assert steps == 120_000 and published["target_update_interval"] == 600
    assert published["net_arch"] == [256, 256] and published["gamma"] == 0.98
    for plant, (budget, hp) in gp.ZOO_DQN.items():
        assert gp.zoo_hyperparams(plant, budget) == hp
        resolved = resolve_dqn_hyperparams(budget, gp.zoo_hyperparams(plant, budget))
        assert {k: resolved[k] for k in hp} == hp  # every name is one the peer takes
    small = gp.zoo_hyperparams("mountain_car", 600)
    assert small["learning_starts"] == 150 and small["buffer_size"] == 600
    assert gp.zoo_hyperparams("acrobot", 600)["learning_starts"] == 0


def test_quick_run_end_to_end(tmp_path: Path) -> None:
    args = gp.parse_args(["--quick", "--out", str(tmp_path / "q")])
    assert args.plants == ["mountain_car"] and args.seeds == 1 and args.steps == 600
    res = gp.run_plants(args, echo=lambda m: None)
    out = Path(res["out"])
    md = (out / "gym_plants.md").read_text(encoding="utf-8")
    assert md == res["table_md"]
    assert "## gym-mountain-car (MountainCar-v0)" in md
    assert "| SPT-CPACE (library defaults) | 600 |" in md
    assert "| best known reach time (oracle:" in md
    data = json.loads((out / "gym_plants.json").read_text(encoding="utf-8"))
    labels = [m["label"] for m in data["plants"]["mountain_car"]["methods"]]
    if peers_available():
        assert labels == [gp.LABELS["spt-cpace"], gp.LABELS["dqn"], gp.LABELS["dqn-zoo"]]
        assert (out / "mountain_car" / "zoo_dqn" / "seed0" / "episodes.csv").is_file()
    else:
        assert labels == [gp.LABELS["spt-cpace"]]
    best = data["plants"]["mountain_car"]["best_known"]
    assert sum(best["counts"].values()) == 5
    assert (out / "mountain_car" / "compare.md").is_file()
