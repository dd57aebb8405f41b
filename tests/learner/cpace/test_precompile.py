"""The precompiled kernels are the ones a default run calls (no other specialisation)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from spt_dgpq import _numba
from spt_dgpq.learner.cpace.kernels.precompile import DEPLOY, GROUPS, TRAIN, precompile

ROOT = Path(__file__).resolve().parents[3]

_SCRIPT = """
import gymnasium as gym
import spt_dgpq
from spt_dgpq.envs import TASK_ENV_ID, load_task
from spt_dgpq.learner.cpace.kernels.precompile import DEPLOY, TRAIN, _kernel, signatures

for env in (
    gym.make("spt_dgpq/DCMotor-v0"),
    gym.make(TASK_ENV_ID, **load_task({task!r}).env_kwargs()),
):
    agent = spt_dgpq.SPTCPace(env, seed=0).learn(2000)
    agent.save({model!r})
    again = spt_dgpq.SPTCPace.load({model!r}, env=env)
    obs, _ = env.reset(seed=3)
    for _ in range(40):
        obs, _, term, trunc, _ = env.step(int(again.predict(obs)[0]))
        if term or trunc:
            obs, _ = env.reset()
sigs = signatures()
for key in TRAIN + DEPLOY:
    got = _kernel(*key).signatures
    assert got == [sigs[key]], (key, [str(s) for s in got], str(sigs[key]))
print("same")
"""


@pytest.mark.skipif(not _numba.NUMBA_ENABLED, reason="needs numba")
def test_a_default_run_compiles_exactly_the_declared_signatures(tmp_path: Path) -> None:
    task = str(ROOT / "examples" / "tasks" / "double_integrator.toml")
    code = _SCRIPT.format(task=task, model=str(tmp_path / "m.zip"))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "same"


def test_the_groups_cover_each_kernel_once() -> None:
    assert set(GROUPS) == {"train", "deploy"}
    assert len(set(TRAIN + DEPLOY)) == len(TRAIN) + len(DEPLOY)


def test_precompile_loads_every_kernel_of_a_group() -> None:
    expected = len(DEPLOY) if _numba.NUMBA_ENABLED else 0
    assert precompile("deploy") == expected
    with pytest.raises(KeyError):
        precompile("everything")
