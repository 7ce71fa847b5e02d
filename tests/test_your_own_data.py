"""A stranger's dataset end to end (docs/your_own_data.md): record a Minari dataset of an env the project does not
register, train options on it with nothing but its id, evaluate them, and run MPO over them in that env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from sb3_mo2.cli import main


@pytest.mark.parametrize(("env_id", "action_type"), [("Acrobot-v1", "discrete"), ("Pendulum-v1", "box")])
def test_record_train_evaluate_and_transfer_with_only_the_ids(env_id, action_type, tmp_path, monkeypatch, capsys):
    from sb3_mo2 import MPO, OptionEnv
    from sb3_mo2.options.policy import OptionPolicy

    monkeypatch.chdir(tmp_path)  # a fresh directory
    dataset_id = f"someone/{env_id.split('-')[0].lower()}-random-v0"
    assert main(["record", env_id, "--steps", "800", "--dataset-id", dataset_id, "--no-progress"]) == 0
    assert f"next: sb3-mo2 train-options --dataset {dataset_id}" in capsys.readouterr().out
    assert main(["train-options", "--dataset", dataset_id, "--print-config"]) == 0
    printed = capsys.readouterr().out
    assert "net_arch:\n- 64\n- 64" in printed and "seq_len: 100" in printed  # sizes from the spaces, T from the data
    assert main(["train-options", "--dataset", dataset_id, "--steps", "3", "--no-progress", "--no-eval"]) == 0
    assert "no --config: the generic setting" in capsys.readouterr().out
    options = OptionPolicy.load("options_mo2.pt")
    assert options.discrete_actions == (action_type == "discrete")
    assert options.observation_spec.describe().startswith("<observation>")  # a Box observation, as it is
    assert main(["evaluate-options", "options_mo2.pt", "--val-batches", "1", "--rollouts", "1"]) == 0
    report = capsys.readouterr().out
    assert "bottleneck lifts: does not apply: the env offers no grid geometry" in report
    assert "CE(p~T), rollout durations: applies" in report and "switch_rate" in report and "junction_lift" not in report
    env = OptionEnv(gym.make(env_id), "options_mo2.pt", max_option_steps=10)
    model = MPO("MlpPolicy", env, learning_starts=10, batch_size=8, policy_kwargs={"net_arch": [16]}, seed=0)
    model.learn(20)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (options.state_dim,) and env.action_space.contains(int(model.predict(obs)[0]))
    # an env whose spaces do not fit is refused in one line
    other = "CartPole-v1" if action_type == "discrete" else "MountainCarContinuous-v0"
    with pytest.raises(ValueError, match=r"^OptionEnv: ") as info:
        OptionEnv(gym.make(other), "options_mo2.pt")
    assert "\n" not in str(info.value)


def test_a_dict_dataset_takes_every_key_but_the_goal_and_named_keys(minari_root, tmp_path):
    """A goal-conditioned (Dict) dataset: the default state leaves the goal out; a config can name keys and slices."""
    from sb3_mo2.data.record import record_dataset
    from sb3_mo2.data.sequences import SequenceDataset
    from sb3_mo2.offline.trainer import MO2

    env = gym.wrappers.TimeLimit(_GoalReacher(), max_episode_steps=30)
    record_dataset(env, "random", "someone/reacher-goal-v0", 300)
    data = SequenceDataset("someone/reacher-goal-v0", seq_len=10)
    assert data.observation_spec.keys == ("position", "velocity") and data.state_dim == 4
    named = SequenceDataset("someone/reacher-goal-v0", seq_len=10, observation=["velocity", "position[0:1]"])
    assert named.state_dim == 3
    trainer = MO2(
        "someone/reacher-goal-v0",
        alpha=0.2,
        observation={"keys": ["position", "velocity"], "position_dims": [0, 1]},
        seq_len=10,
        batch_size=4,
        net_arch=(8,),
        controller_component_size=4,
        eval_interval=None,
        verbose=0,
    )
    assert trainer.transition_model.target_dims == [0, 1]  # p~T predicts the position the spec names
    trainer.learn(2)
    with pytest.raises(ValueError, match="'desired_goal' is a goal key"):
        SequenceDataset("someone/reacher-goal-v0", seq_len=10, observation=["position", "desired_goal"])
    assert np.isfinite(trainer.validate()["bc"])


class _GoalReacher(gym.Env):
    """A point that moves by its action, with a goal in its Dict observation."""

    def __init__(self):
        box = gym.spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.observation_space = gym.spaces.Dict({"position": box, "velocity": box, "desired_goal": box})
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def _obs(self):
        return {"position": self.p.copy(), "velocity": self.v.copy(), "desired_goal": self.g.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p, self.v, self.g = np.zeros(2), np.zeros(2), self.np_random.uniform(-1, 1, 2)
        return self._obs(), {}

    def step(self, action):
        self.v = 0.1 * np.asarray(action, dtype=np.float64)
        self.p = self.p + self.v
        return self._obs(), -float(np.linalg.norm(self.p - self.g)), False, False, {}
