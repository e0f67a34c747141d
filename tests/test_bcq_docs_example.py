"""Runs the code blocks of docs/bcq.md as written: the Jackal example and the gymnasium replay-buffer example."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

DOC = Path(__file__).resolve().parents[1] / "docs" / "bcq.md"


def code_block_after(marker: str) -> str:
    """The first ```python block after ``marker`` in docs/bcq.md."""
    text = DOC.read_text()
    at = text.find(marker)
    assert at >= 0, f"{DOC}: no {marker!r}"
    match = re.compile(r"```python\n(.*?)```", re.S).search(text, at)
    assert match, f"{DOC}: no python block after {marker!r}"
    return match.group(1)


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_jackal_example_runs(one_thread):
    ns: dict = {}
    exec(compile(code_block_after("## Example (runs as is)"), f"{DOC}:jackal-example", "exec"), ns)
    assert ns["action"].shape == (4, 2)
    low, high = ns["low"], ns["high"]
    assert ((ns["action"] >= low) & (ns["action"] <= high)).all()
    assert ns["policy"].state_key == "psi"


def test_gym_replay_buffer_example_trains_and_evaluates_deterministically(one_thread, capsys):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    ns: dict = {}
    exec(compile(code_block_after("<!-- bcq-gym-example -->"), f"{DOC}:gym-example", "exec"), ns)
    history, env, policy, episode = ns["history"], ns["env"], ns["policy"], ns["episode"]
    assert len(history) == 300
    recon = torch.stack([h["recon"] for h in history])
    assert torch.isfinite(torch.stack([h["loss_qvalue"] for h in history])).all()
    # the VAE learns the behaviour actions through its latent: measured 0.34 -> 0.12 in [-1, 1]
    # units (0.33 = the variance of the uniform random actions, i.e. predicting their mean)
    assert recon[-50:].mean() < 0.5 * recon[:50].mean(), (recon[:50].mean(), recon[-50:].mean())
    assert episode.batch_size == (200,) and env.action_spec.is_in(episode["action"])
    torch.testing.assert_close(policy.spec["action"].space.low, env.action_spec.space.low)
    assert policy.in_keys == ["observation"] and policy.out_keys == ["action"]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        env.set_seed(1)
        again = env.rollout(200, policy)
    torch.testing.assert_close(again["action"], episode["action"], rtol=0, atol=0)
    assert "return" in capsys.readouterr().out
    env.close()
