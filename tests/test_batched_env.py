"""BatchedGymEnv: N in-process gymnasium envs as one TorchRL env, checked step by step
against the same gymnasium envs driven by hand (and against TorchRL's GymWrapper)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from gvfrl.agents.online import CumulantObservation, make_online_env, unwrapped_envs
from gvfrl.config import TorcsEnvConfig, make_env_from_config
from gvfrl.envs import BatchedGymEnv
from torchrl.envs.utils import check_env_specs

pytestmark = pytest.mark.usefixtures("one_torch_thread")

OBS_KEYS = ("pixels", "speed", "last_action", "cumulant")


def env_cfg():
    return OmegaConf.structured(TorcsEnvConfig(roads=["dirt-2", "forza"], max_steps=9))


def gym_env():
    return CumulantObservation(make_env_from_config(env_cfg()))


def action_sequence(n_steps, n_envs, seed=0):
    g = np.random.default_rng(seed)
    return g.uniform(-1, 1, (n_steps, n_envs, 2)).astype(np.float32)


def hand_rollout(seed, actions):
    """What env ``seed`` does by hand: reset(seed) (set_seed), reset() (the rollout's first
    reset), then step; reset() after each terminated/truncated step."""
    env = gym_env()
    env.reset(seed=seed)
    obs, _ = env.reset()
    rows = []
    for a in actions:
        nxt, r, te, tr, _ = env.step(a)
        rows.append((obs, nxt, r, te, tr))
        obs = env.reset()[0] if (te or tr) else nxt
    return rows


def policy_from(actions):
    step = {"t": 0}

    def policy(td):
        td.set("action", torch.from_numpy(actions[step["t"]]).reshape(td.get("action").shape)
               if "action" in td.keys() else torch.from_numpy(actions[step["t"]]).reshape(*td.batch_size, 2))
        step["t"] += 1
        return td

    return policy


def test_specs_hold():
    check_env_specs(make_online_env(env_cfg(), num_envs=3, seed=0))


@pytest.mark.parametrize("n_envs", [1, 3])
def test_each_batch_entry_is_the_gym_env_run_by_hand(n_envs):
    n_steps = 25  # max_steps 9: every env is truncated (and reset) twice
    actions = action_sequence(n_steps, n_envs)
    env = make_online_env(env_cfg(), num_envs=n_envs, seed=7)
    roll = env.rollout(n_steps, policy_from(actions), break_when_any_done=False)
    assert roll.batch_size == (n_envs, n_steps)
    resets = 0
    for i in range(n_envs):
        ref = hand_rollout(7 + i, actions[:, i])
        for t, (obs, nxt, r, te, tr) in enumerate(ref):
            row = roll[i, t]
            for k in OBS_KEYS:
                assert np.array_equal(row[k].numpy(), np.asarray(obs[k])), (i, t, k)
                assert np.array_equal(row["next", k].numpy(), np.asarray(nxt[k])), (i, t, k)
            assert float(row["next", "reward"]) == pytest.approx(r, abs=1e-6)
            assert bool(row["next", "terminated"]) == te and bool(row["next", "truncated"]) == tr
            assert bool(row["next", "done"]) == (te or tr)
            resets += te or tr
    assert resets >= 2 * n_envs


def test_one_batched_env_equals_gym_wrapper():
    actions = action_sequence(20, 1, seed=3)
    a = make_online_env(env_cfg(), seed=5).rollout(20, policy_from(actions[:, 0]), break_when_any_done=False)
    b = make_online_env(env_cfg(), seed=5, num_envs=1).rollout(20, policy_from(actions), break_when_any_done=False)[0]
    for key in [*OBS_KEYS, *[("next", k) for k in (*OBS_KEYS, "reward", "done", "terminated", "truncated")]]:
        assert torch.equal(a[key], b[key]), key


def test_envs_are_reachable_and_bad_input_is_named():
    env = make_online_env(env_cfg(), num_envs=2, seed=0)
    envs = unwrapped_envs(env)
    assert len(envs) == 2 and envs[0] is not envs[1]
    with pytest.raises(ValueError, match="num_envs must be >= 1"):
        make_online_env(env_cfg(), num_envs=0)
    with pytest.raises(ValueError, match="at least one env"):
        BatchedGymEnv([])
    import gymnasium as gym
    with pytest.raises(TypeError, match="must be a Dict"):
        BatchedGymEnv([gym.make("CartPole-v1")])
