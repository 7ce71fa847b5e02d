"""Short seeded runs of MPO (over the scripted corridor options on PointMazeTransfer) and HO2Online (on Pendulum)
against the fingerprints they gave when these tests were written: a change to either algorithm's arithmetic, its
sampling or its use of the random generators shows here.

The fingerprints are the sum and the sum of absolute values of every learnt tensor (networks, duals, optimizer
moments) after the run, in float64. They were recorded on one machine; another CPU may round a few float32 operations
differently, so they are compared to 1e-5 relative, far tighter than any change to the algorithms moves them (the same
machine reproduces them bit for bit).
"""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch as th

import sb3_mo2  # noqa: F401  (registers sb3_mo2/PointMazeTransfer-v0)
from sb3_mo2 import HO2Online, OptionEnv
from sb3_mo2.mpo import MPO

#: run name -> (gradient steps, sum, sum of absolute values), recorded before MPO and HO2Online shared their base (the
#: code after it gave the same to the last digit)
FINGERPRINTS = {
    "_mpo_corridor": (60, 212.44351110753456, 831.6514491888759),
    "_ho2_pendulum": (30, 2032.0036522173498, 3069.6505840603254),
}


def _fingerprint(model, duals: list[th.Tensor], optimizers: list[th.optim.Optimizer]) -> tuple[int, float, float]:
    tensors = [*model.policy.state_dict().values(), *duals]
    for optimizer in optimizers:
        tensors += [value for state in optimizer.state_dict()["state"].values() for value in state.values()]
    flat = th.cat([th.as_tensor(t).detach().double().reshape(-1) for t in tensors])
    return model._n_updates, float(flat.sum()), float(flat.abs().sum())


def _mpo_corridor() -> tuple[int, float, float]:
    env = OptionEnv(
        gym.make("sb3_mo2/PointMazeTransfer-v0", max_episode_steps=400), "scripted:corridor", gamma=0.999, max_option_steps=30
    )
    model = MPO(
        "MlpPolicy",
        env,
        gamma=0.999,
        learning_starts=60,
        batch_size=32,
        target_update_interval=10,
        policy_kwargs={"net_arch": [32, 32]},
        seed=3,
    )
    assert model.use_action_masks  # the corridor options define available(state)
    model.learn(120)
    return _fingerprint(model, [model.log_temperature, model.log_kl_dual], [model.policy.optimizer])


def _ho2_pendulum() -> tuple[int, float, float]:
    model = HO2Online(
        "MlpPolicy",
        gym.make("Pendulum-v1"),
        learning_starts=50,
        batch_size=4,
        trajectory_length=4,
        action_samples=2,
        target_update_interval=20,
        policy_kwargs={"num_options": 3, "net_arch": [16, 16], "controller_component_size": 8},
        seed=6,
    )
    model.learn(110)
    return _fingerprint(model, model._duals, [model.policy.optimizer, model.policy.critic_optimizer, model.dual_optimizer])


@pytest.mark.parametrize("run", [_mpo_corridor, _ho2_pendulum], ids=["mpo_corridor", "ho2_pendulum"])
def test_seeded_runs_reproduce_their_fingerprints(run):
    steps, total, total_abs = run()
    expected_steps, expected_total, expected_abs = FINGERPRINTS[run.__name__]
    assert steps == expected_steps
    assert total == pytest.approx(expected_total, rel=1e-5)
    assert total_abs == pytest.approx(expected_abs, rel=1e-5)
