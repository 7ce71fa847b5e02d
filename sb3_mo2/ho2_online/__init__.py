"""Online HO2 (Hindsight Off-policy Options) for continuous actions: the MO2 paper's "HO2 scratch" baseline."""

from sb3_mo2.ho2_online.buffers import SnippetReplayBuffer, SnippetSamples
from sb3_mo2.ho2_online.ho2 import HO2Online, MlpPolicy
from sb3_mo2.ho2_online.policies import HO2Policy, OptionCritic
from sb3_mo2.ho2_online.wrappers import OptionStateObservation

__all__ = [
    "HO2Online",
    "HO2Policy",
    "MlpPolicy",
    "OptionCritic",
    "OptionStateObservation",
    "SnippetReplayBuffer",
    "SnippetSamples",
]
