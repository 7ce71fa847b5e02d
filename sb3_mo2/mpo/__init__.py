"""Categorical MPO for Stable-Baselines3 (discrete actions; semi-MDP and MDP value learning on OptionEnv)."""

from sb3_mo2.mpo.buffers import OptionDictReplayBuffer, OptionReplayBuffer
from sb3_mo2.mpo.mpo import MPO
from sb3_mo2.mpo.policies import CnnPolicy, MlpPolicy, MPOPolicy, MultiInputPolicy

__all__ = ["MPO", "CnnPolicy", "MPOPolicy", "MlpPolicy", "MultiInputPolicy", "OptionDictReplayBuffer", "OptionReplayBuffer"]
