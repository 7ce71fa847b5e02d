"""The env protocols the package's learners read, so that they work over any env that speaks them.

``MPO`` inspects no env class: it asks a (vectorised) env for these methods, attributes and info keys, and
``sb3_mo2.OptionEnv`` speaks all of them. An env of your own can speak any subset:

- ``action_masks() -> bool[n_actions]``: the actions available at the current state (sb3-contrib's protocol, which
  ``MaskablePPO`` reads). With it, MPO masks unavailable actions in acting, in its E-step and M-step and in the
  bootstrap value. ``info["action_mask"]`` after a step: the mask at the state the step reached (the terminal state
  at an episode's end); without it MPO asks ``action_masks()`` after the step.
- ``has_availability`` (attribute, optional): whether ``action_masks()`` reports availability (``True``) or is all
  True by construction (``False``: an ``OptionEnv`` over options without ``available``), so that a learner need not
  mask. Where an env does not say, having ``action_masks()`` counts as reporting masks.
- ``availability_fn`` (attribute, optional): ``state -> bool[n_actions]``, the mask of an observation, with which
  ``MPO.predict(obs)`` masks without the env.
- ``info["option_duration"] = k`` and ``info["discount"] = gamma**k`` after a step that ran ``k`` primitive steps
  (a semi-MDP decision): the replay buffer stores the discount per transition (``gamma`` where the info has none).
- ``option_gamma`` (attribute, optional): the ``gamma`` of those discounts; a learner with another ``gamma`` refuses
  the env, since its option returns and discounts would disagree with the learner's.
- ``set_record_transitions(enabled)`` (method): after ``set_record_transitions(True)`` every step's
  ``info["primitive_transitions"]`` holds the per-timestep transitions of the execution (``states`` [k + 1, D],
  ``rewards`` [k], ``betas`` [k], and ``action_masks`` [k + 1, n_actions] with availability): what MPO's MDP value
  learning (``value_learning="mdp"``) learns from.

The functions below take a Stable-Baselines3 ``VecEnv`` (every sub-env must speak a protocol for it to count; the
attributes are found through wrappers, as ``VecEnv.get_attr`` finds them).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

__all__ = [
    "ACTION_MASKS_METHOD",
    "RECORD_TRANSITIONS_METHOD",
    "availability_function",
    "option_gammas",
    "record_primitive_transitions",
    "reports_action_masks",
]

#: sb3-contrib's method name (``sb3_contrib.common.maskable.utils.EXPECTED_METHOD_NAME``)
ACTION_MASKS_METHOD = "action_masks"
#: the method that switches ``info["primitive_transitions"]`` on
RECORD_TRANSITIONS_METHOD = "set_record_transitions"


def _attribute(env: VecEnv, name: str, indices: list[int] | None = None) -> list[Any] | None:
    try:
        return env.get_attr(name, indices)
    except AttributeError:
        return None


def reports_action_masks(env: VecEnv) -> bool:
    """Whether the env reports action masks: every sub-env says ``has_availability = True``, or, where they do not
    say, every sub-env has ``action_masks()`` (sb3-contrib's ``is_masking_supported``).

    :param env: the vectorised env
    """
    declared = _attribute(env, "has_availability")
    if declared is not None:
        return all(declared)
    return env.has_attr(ACTION_MASKS_METHOD)


def availability_function(env: VecEnv) -> Callable[[Any], Any] | None:
    """The first sub-env's ``availability_fn`` (``state -> bool[n_actions]``), or None where it has none.

    :param env: the vectorised env
    """
    found = _attribute(env, "availability_fn", [0])
    return None if found is None else found[0]


def option_gammas(env: VecEnv) -> list[float] | None:
    """The sub-envs' ``option_gamma`` (the gamma of their ``info["discount"] = gamma**k``), or None without it.

    :param env: the vectorised env
    """
    found = _attribute(env, "option_gamma")
    return None if found is None else [float(gamma) for gamma in found]


def record_primitive_transitions(env: VecEnv) -> bool:
    """Ask every sub-env for ``info["primitive_transitions"]`` (``set_record_transitions(True)``).

    :param env: the vectorised env
    :return: False (and nothing asked) where a sub-env has no ``set_record_transitions``
    """
    if not env.has_attr(RECORD_TRANSITIONS_METHOD):
        return False
    env.env_method(RECORD_TRANSITIONS_METHOD, True)
    return True
