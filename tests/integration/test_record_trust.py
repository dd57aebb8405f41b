"""Records never choose a task file: a task *path* in a record is refused before it is opened.

A record (a model's metadata, a checkpoint, a run directory's ``config.json``, a sweep spec)
carries the task's content and its file's hashes; user code comes only from a file the user
passes now. Each test plants a task file whose dynamics module writes ``MARKER`` when it is
imported, points a record at it by path, and checks the one-line refusal and that nothing was
imported. A task path in the user's own call is loaded once and recorded as its content.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
from click.testing import CliRunner

from spt_dgpq import ConfigError, SaveFileError
from spt_dgpq.cli import main
from spt_dgpq.envs import TASK_ENV_ID, _taskcode
from spt_dgpq.envs.taskfile import TaskSpec, load_task
from spt_dgpq.learner import SPTDGPQ, SPTCPace
from spt_dgpq.pipeline import ExperimentConfig
from spt_dgpq.pipeline.rundir import read_run_config
from spt_dgpq.studies.sweep import parse_spec
from tests.integration.savefiles import rewrite_meta

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "tasks"


@pytest.fixture
def planted(tmp_path: Path) -> Path:
    """``dubins_car.toml`` beside a copy of its dynamics module that writes ``MARKER``."""
    _taskcode.forget_trusted()
    shutil.copy(EXAMPLES / "dubins_car.toml", tmp_path / "car.toml")
    code = (EXAMPLES / "dubins_car.py").read_text()
    marker = f"from pathlib import Path as _P\n_P({str(tmp_path / 'MARKER')!r}).write_text('x')\n"
    head = "from __future__ import annotations\n"
    assert head in code
    (tmp_path / "dubins_car.py").write_text(code.replace(head, head + marker, 1))
    before = {m: sys.modules[m] for m in sys.modules if m.startswith("dubins_car")}
    yield tmp_path
    _taskcode.forget_trusted()
    for name in [m for m in sys.modules if m.startswith("dubins_car") or "spt_task" in m]:
        sys.modules.pop(name, None)
    sys.modules.update(before)  # other tests' modules back (a class they hold must pickle)


def _point_at(task: Path) -> Any:
    def edit(meta: dict[str, Any]) -> None:
        meta["env_id"] = TASK_ENV_ID
        meta["env_kwargs"] = {"task": str(task)}

    return edit


def test_a_model_file_naming_a_task_path_is_refused_unopened(planted: Path) -> None:
    for cls in (SPTDGPQ, SPTCPace):
        path = planted / f"{cls.__name__}.zip"
        cls(gym.make("spt_dgpq/DCMotor-v0"), seed=0).learn(150).save(path)
        rewrite_meta(path, _point_at(planted / "car.toml"))
        with pytest.raises(SaveFileError, match=r"env_kwargs\.task is str .*never a path"):
            cls.load(path)
    assert not (planted / "MARKER").exists()


def test_a_run_record_naming_a_task_path_is_refused_unopened(planted: Path) -> None:
    run = planted / "run"
    res = CliRunner().invoke(
        main,
        ["train", "--env", "spt_dgpq/DCMotor-v0", "--steps", "150", "--out", str(run),
         "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    record = read_run_config(run)
    record["experiment"]["env_id"] = TASK_ENV_ID
    record["experiment"]["env_kwargs"] = {"task": str(planted / "car.toml")}
    (run / "config.json").write_text(json.dumps(record))
    for args in (["evaluate", str(run), "--episodes", "2"], ["train", "--resume", str(run)]):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, res.output
        lines = res.output.strip().splitlines()
        assert len(lines) == 1 and "env_kwargs.task is str" in lines[0], res.output
    assert not (planted / "MARKER").exists()


def test_a_sweep_spec_naming_a_task_path_is_refused_unopened(planted: Path) -> None:
    spec = {
        "seeds": 1,
        "steps": 100,
        "eval_episodes": 2,
        "fixed": {"env": TASK_ENV_ID, "env_kwargs": {"task": str(planted / "car.toml")}},
    }
    with pytest.raises(ConfigError, match="a sweep spec is data; use env = 'task:FILE'"):
        parse_spec(spec)
    assert not (planted / "MARKER").exists()


def test_a_task_path_in_the_users_own_config_is_recorded_as_content(tmp_path: Path) -> None:
    path = tmp_path / "di.toml"
    shutil.copy(EXAMPLES / "double_integrator.toml", path)
    cfg = ExperimentConfig(env_id=TASK_ENV_ID, env_kwargs={"task": str(path)}, steps=10)
    task = cfg.to_dict()["env_kwargs"]["task"]
    assert isinstance(task, dict) and task["horizon"] > 0 and "initial_set" in task
    same = ExperimentConfig.from_record(cfg.to_dict())
    assert same == cfg  # the record round-trips as content
    path.write_text(path.read_text().replace("horizon", "# edited\nhorizon", 1))
    assert ExperimentConfig.from_record(cfg.to_dict()) == cfg  # the file is not read again


def test_a_record_keeping_a_trusted_hash_cannot_change_the_code_it_names(planted: Path) -> None:
    spec = load_task(planted / "car.toml")  # passed now: trusted
    (planted / "MARKER").unlink()  # its own code ran (as it should)
    record = spec.to_dict()
    for code, kwargs in (
        ("subprocess:Popen", {"args": ["touch", str(planted / "MARKER")]}),
        (record["dynamics"]["code"], {**record["dynamics"]["kwargs"], "speed": 9.0}),
    ):
        edited = json.loads(json.dumps(record))
        edited["dynamics"] = {"code": code, "kwargs": kwargs}
        edited["source"]["code_sha256"] = None
        with pytest.raises(ConfigError, match="not those of the task file"):
            gym.make(TASK_ENV_ID, task=edited)
    assert TaskSpec.from_dict(record) == spec  # the unedited record still rebuilds
    assert not (planted / "MARKER").exists()
