"""Categorical MPO (Maximum a posteriori Policy Optimisation) for discrete actions, as an SB3 OffPolicyAlgorithm.

The online transfer learner of MO2 (paper section 3.3, appendix B.2: "The RL setup is akin to CMPO"): a new
categorical controller over frozen options is trained with MPO on ``OptionEnv``. Per gradient step:

- critic: TD(0) towards y = r + (1 - done) * discount * [(1 - beta) Q'(s', a) + beta V'(s')] with the exact
  V'(s') = sum_a pi'(a|s') Q'(s', a) (primes: target networks). ``discount`` is the replay sample's own:
  gamma^k for an option that ran k steps (semi-MDP), gamma for a primitive step. ``beta`` = 1 except in
  ``value_learning="mdp"``, where it is beta(s_{t+1}, o_t) of the executing option (intra-option target).
  With ``n_steps=n`` (semi-MDP only) r sums the option returns of the next n decisions, discount is the product of
  their gamma^k and s' is the state the n-th one reached (see ``sb3_mo2.mpo.buffers``).
- E-step over all actions: q(a|s) proportional to pi'(a|s) exp(Q'(s,a) / eta), eta the dual of KL(q || pi') <= epsilon.
- M-step: cross-entropy of pi to q plus kl_dual * KL(pi' || pi), kl_dual the dual of KL(pi' || pi) <= epsilon_kl
  (the papers' alpha; named apart here from MO2's predictability weight ``alpha``).

Option availability (initiation sets): on an ``OptionEnv`` whose options define ``available(state)`` (or any env with
sb3-contrib's ``action_masks()`` method), the unavailable options are masked out exactly, with probability 0, in
acting (``predict`` and exploration, the warm-up's uniform draws included), in the E-step and the M-step at s and in
the bootstrap value V'(s'). Without the mask an MPO controller over scripted corridor options collapses onto options
that cannot move (benchmarks/RESULTS.md, "What makes MPO learn on the transfer mazes").
"""

from __future__ import annotations

import numbers
import warnings
from typing import Any, ClassVar

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from sb3_contrib.common.maskable.utils import get_action_masks
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import FloatSchedule, get_parameters_by_name, polyak_update
from typing_extensions import Unpack

from sb3_mo2.common.checks import check_float
from sb3_mo2.common.duals import clamp_duals, dual_value, new_dual, set_dual_grad
from sb3_mo2.common.env_protocols import (
    availability_function,
    option_gammas,
    record_primitive_transitions,
    reports_action_masks,
)
from sb3_mo2.common.off_policy import (
    OffPolicySettings,
    OptionOffPolicyAlgorithm,
    RenamedAttribute,
    check_learning_rate,
    check_positive,
)
from sb3_mo2.mpo.buffers import VALUE_LEARNING_MODES, OptionDictReplayBuffer, OptionReplayBuffer
from sb3_mo2.mpo.losses import categorical_mpo_update, intra_option_target
from sb3_mo2.mpo.policies import CategoricalActor, CnnPolicy, DiscreteCritic, MlpPolicy, MPOPolicy, MultiInputPolicy

#: Averaged over the gradient steps of each ``train`` call; the policy diagnostics (actor_loss, entropy_q,
#: entropy_pi, loss_temperature, loss_kl_dual) are those of its last minibatch.
_STAT_NAMES = ("critic_loss", "q_mean", "eta", "kl_dual", "kl", "kl_q")
#: The logged names of :func:`~sb3_mo2.mpo.losses.categorical_mpo_update`'s diagnostics where they differ: SB3's
#: ``actor_loss`` for the policy loss (the earlier logs had ``loss_policy``, and ``loss_alpha`` for ``loss_kl_dual``).
_DIAGNOSTIC_NAMES = {"loss_policy": "actor_loss"}
#: Most replay rows drawn at once in ``train`` (one index draw and one gather per field).
_MAX_CHUNK_ROWS = 8192
#: Most replay rows per pass of the target networks in ``train``.
_TARGET_PASS_ROWS = 256
#: Option executions shorter than this many primitive steps count as "doing nothing" for the warning below.
SHORT_EXECUTION_STEPS = 2
#: After every this many option executions, warn (once per run) if more than half of them were short.
SHORT_EXECUTION_CHECK = 200


def _slice_samples(data: Any, rows: slice) -> Any:
    """The rows ``rows`` of every field of a replay sample (a NamedTuple of tensors, dicts of tensors or None)."""
    if rows == slice(0, len(data.actions)):
        return data
    return type(data)(
        *({k: v[rows] for k, v in x.items()} if isinstance(x, dict) else None if x is None else x[rows] for x in data)
    )


class MPO(OptionOffPolicyAlgorithm):
    """Categorical MPO for Discrete action spaces, with semi-MDP or MDP (intra-option) value learning on OptionEnv.

    :param policy: ``"MlpPolicy"``, ``"CnnPolicy"``, ``"MultiInputPolicy"`` or an ``MPOPolicy`` subclass
    :param env: the environment (an ``OptionEnv`` for option-level transfer; any Discrete-action env works)
    :param learning_rate: policy (pi) learning rate, constant or schedule (paper: 1e-4)
    :param critic_learning_rate: Q learning rate (None: same as ``learning_rate``; paper: 1e-4)
    :param epsilon: E-step bound on KL(q || pi_target) (paper transfer: 1; acme default 0.1)
    :param epsilon_kl: M-step trust region bound on KL(pi_target || pi) (paper transfer: 1)
    :param init_temperature: initial eta
    :param init_kl_dual: initial value of the M-step dual of KL(pi_target || pi) <= epsilon_kl (the papers' alpha)
    :param critic_loss: ``"mse"`` (0.5 squared TD error) or ``"huber"`` (smooth L1)
    :param value_learning: ``"smdp"`` (one TD(0) step per option execution with discount gamma^k) or ``"mdp"``
        (per primitive step, intra-option target; needs an env that reports the per-timestep transitions of its
        option executions: an ``OptionEnv``, or another with ``set_record_transitions``, see
        :mod:`sb3_mo2.common.env_protocols`)
    :param use_action_masks: mask unavailable actions (options) in acting, the E-step and the bootstrap value. None
        (default): whenever the env reports masks (:mod:`sb3_mo2.common.env_protocols`), i.e. an ``OptionEnv`` whose
        options define ``available(state)``, or another env with an ``action_masks()`` method (sb3-contrib's protocol)
    :param data_grad_ratio: env steps (option decisions on an ``OptionEnv``) per gradient step, the paper's
        "data-grad ratio" (its sweep: 50, 500, 5000). When given it sets ``train_freq`` and ``gradient_steps``: a ratio
        r >= 1 trains one gradient step every round(r) steps, r < 1 trains round(1 / r) gradient steps every step
    :param _init_setup_model: build the networks at construction
    :param init_alpha: deprecated name of ``init_kl_dual`` (``alpha`` is MO2's predictability weight); warns
    :param kwargs: Stable-Baselines3's settings (:class:`~sb3_mo2.common.off_policy.OffPolicySettings`, checked there),
        as keywords. MPO's defaults: ``batch_size=256`` (paper), ``train_freq=1``, ``target_update_interval=100``
        with ``tau=1.0`` (acme's periodic copy), ``n_steps=1``; the others are
        :data:`~sb3_mo2.common.off_policy.SHARED_DEFAULTS` (``buffer_size=1_000_000``, ``learning_starts=1000``,
        ``gamma=0.99``, ``gradient_steps=1``, ``dual_learning_rate=1e-2`` for eta and kl_dual, ``max_grad_norm=40``,
        ``stats_window_size=100``, ``verbose=0``, ``device="auto"``). For MPO, ``buffer_size`` counts primitive
        transitions in ``"mdp"`` mode; ``learning_starts`` steps act uniformly at random; ``replay_buffer_class`` None
        is ``OptionReplayBuffer`` / ``OptionDictReplayBuffer``; ``max_grad_norm`` clips the global gradient norm of
        actor and critic together; ``n_steps`` (``"smdp"`` only) is the number of decisions per critic target: the
        target of a decision sums the option returns of the next n decisions of its episode, discounted by their
        gamma^k, and bootstraps V' at the state the n-th one reached (uncorrected n-step returns, as acme's and
        SB3's; 1: TD(0); on PointMazeTransfer 3-step targets learnt worse than 1-step ones, benchmarks/RESULTS.md,
        "What makes MPO learn on the transfer mazes"); ``n_step`` is its deprecated name (warns)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }
    default_settings: ClassVar[OffPolicySettings] = {
        "batch_size": 256,
        "train_freq": 1,
        "target_update_interval": 100,
        "n_steps": 1,
    }
    policy: MPOPolicy
    actor: CategoricalActor
    actor_target: CategoricalActor
    critic: DiscreteCritic
    critic_target: DiscreteCritic

    def __init__(
        self,
        policy: str | type[MPOPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-4,
        critic_learning_rate: float | Schedule | None = None,
        *,
        epsilon: float = 0.1,
        epsilon_kl: float = 0.01,
        init_temperature: float = 1.0,
        init_kl_dual: float = 1.0,
        critic_loss: str = "mse",
        value_learning: str = "smdp",
        use_action_masks: bool | None = None,
        data_grad_ratio: float | None = None,
        _init_setup_model: bool = True,
        init_alpha: float | None = None,
        **kwargs: Unpack[OffPolicySettings],
    ) -> None:
        if init_alpha is not None:
            check_float("MPO: init_alpha", init_alpha, positive=True)
            warnings.warn(
                "MPO: init_alpha is deprecated, use init_kl_dual (the M-step dual; alpha is MO2's predictability weight)",
                FutureWarning,
                stacklevel=2,
            )
            init_kl_dual = init_alpha
        if critic_learning_rate is not None:
            check_learning_rate("MPO: critic_learning_rate", critic_learning_rate)
        if data_grad_ratio is not None:
            kwargs["train_freq"], kwargs["gradient_steps"] = self.ratio_to_schedule(data_grad_ratio)
        super().__init__(policy, env, learning_rate, (spaces.Discrete,), **kwargs)
        self.epsilon, self.epsilon_kl, self.init_temperature, self.init_kl_dual = check_positive(
            "MPO", epsilon=epsilon, epsilon_kl=epsilon_kl, init_temperature=init_temperature, init_kl_dual=init_kl_dual
        ).values()
        if value_learning not in VALUE_LEARNING_MODES:
            raise ValueError(f"MPO: value_learning must be one of {VALUE_LEARNING_MODES}, got {value_learning!r}")
        if self.n_steps > 1 and value_learning == "mdp":
            raise ValueError(
                f"MPO: n_steps={self.n_steps} needs value_learning='smdp' (the intra-option target of 'mdp' bootstraps "
                "through the option's termination at every primitive step)"
            )
        if critic_loss not in ("mse", "huber"):
            raise ValueError(f"MPO: critic_loss must be 'mse' or 'huber', got {critic_loss!r}")
        self.critic_learning_rate = critic_learning_rate
        self.critic_loss = critic_loss
        self.value_learning = value_learning
        self.use_action_masks = use_action_masks
        self.data_grad_ratio = None if data_grad_ratio is None else float(data_grad_ratio)
        self.primitive_steps = 0
        self._executions = 0
        self._short_executions = 0
        self._warned_short_executions = False
        self._mask_fn: Any = None

        if _init_setup_model:
            self._setup_model()

    @staticmethod
    def ratio_to_schedule(data_grad_ratio: float) -> tuple[int, int]:
        """``(train_freq, gradient_steps)`` for a data-grad ratio (env steps per gradient step).

        :param data_grad_ratio: r > 0; r >= 1: one gradient step every round(r) steps; r < 1: round(1 / r) per step
        """
        if isinstance(data_grad_ratio, bool) or not isinstance(data_grad_ratio, numbers.Real):
            raise ValueError(f"MPO: data_grad_ratio must be a finite number > 0, got {data_grad_ratio!r}")
        ratio = float(data_grad_ratio)
        if not np.isfinite(ratio) or ratio <= 0:
            raise ValueError(f"MPO: data_grad_ratio must be a finite number > 0, got {data_grad_ratio!r}")
        if ratio >= 1:
            return max(1, round(ratio)), 1
        return 1, max(1, round(1.0 / ratio))

    # ------------------------------------------------------------------ setup

    def _setup_model(self) -> None:
        self._rename_saved_attributes()
        option_buffer = (OptionReplayBuffer, OptionDictReplayBuffer)
        if self.replay_buffer_class is None:
            is_dict = isinstance(self.observation_space, spaces.Dict)
            self.replay_buffer_class = OptionDictReplayBuffer if is_dict else OptionReplayBuffer
        if issubclass(self.replay_buffer_class, option_buffer):
            self.replay_buffer_kwargs = {
                "gamma": self.gamma,
                "value_learning": self.value_learning,
                "n_steps": self.n_steps,
                **self.replay_buffer_kwargs,
            }
        elif self.value_learning == "mdp":
            raise ValueError("MPO: value_learning='mdp' needs OptionReplayBuffer (leave replay_buffer_class=None)")
        elif self.n_steps > 1:
            raise ValueError(
                "MPO: n_steps > 1 needs OptionReplayBuffer / OptionDictReplayBuffer (leave replay_buffer_class=None)"
            )
        if self.value_learning == "mdp" and isinstance(self.observation_space, spaces.Dict):
            raise ValueError("MPO: value_learning='mdp' needs the agent to observe OptionEnv's option states (a Box)")
        if self.env is not None:
            self._read_env_protocols()
        if self.use_action_masks is None:
            self.use_action_masks = self.env is not None and reports_action_masks(self.env)
        self.use_action_masks = bool(self.use_action_masks)
        if self.use_action_masks and self.env is not None and not reports_action_masks(self.env):
            raise ValueError(
                "MPO: use_action_masks=True needs an env that reports masks: an OptionEnv whose options define "
                "available(state), or an env with an action_masks() method"
            )
        if issubclass(self.replay_buffer_class, option_buffer):
            self.replay_buffer_kwargs = {"action_masks": self.use_action_masks, **self.replay_buffer_kwargs}
        elif self.use_action_masks:
            raise ValueError(
                "MPO: action masks need OptionReplayBuffer / OptionDictReplayBuffer (leave replay_buffer_class=None)"
            )

        super()._setup_model()
        self._create_aliases()
        self.policy.flatten_parameters()  # after the policy is on its device
        self.critic_lr_schedule = (
            self.lr_schedule if self.critic_learning_rate is None else FloatSchedule(self.critic_learning_rate)
        )
        self.log_temperature = new_dual(self.init_temperature, device=self.device)
        self.log_kl_dual = new_dual(self.init_kl_dual, device=self.device)
        # The duals are the optimizer's third parameter group (saved and restored with it).
        self.policy.optimizer.add_param_group(
            {
                "params": [self.log_temperature, self.log_kl_dual],
                "lr": self.dual_learning_rate,
                "weight_decay": 0.0,
                "name": "duals",
            }
        )
        self._update_learning_rates(log=False)
        self._batch_norm_stats = get_parameters_by_name(self.critic, ["running_"]) + get_parameters_by_name(
            self.actor, ["running_"]
        )
        self._batch_norm_stats_target = get_parameters_by_name(self.critic_target, ["running_"]) + get_parameters_by_name(
            self.actor_target, ["running_"]
        )
        self._online_params = [self.policy.flat_critic.data, self.policy.flat_actor.data]
        self._target_params = [self.policy.flat_critic_target.data, self.policy.flat_actor_target.data]

    def _create_aliases(self) -> None:
        self.actor = self.policy.actor
        self.actor_target = self.policy.actor_target
        self.critic = self.policy.critic
        self.critic_target = self.policy.critic_target

    def _read_env_protocols(self) -> None:
        """Read what the env reports (:mod:`sb3_mo2.common.env_protocols`): in "mdp" mode ask it for the per-timestep
        transitions, take its availability function for ``predict`` and check its discounts' gamma."""
        assert self.env is not None
        if self.value_learning == "mdp" and not record_primitive_transitions(self.env):
            raise ValueError(
                "MPO: value_learning='mdp' needs an OptionEnv, or another env that reports the per-timestep transitions "
                "of its option executions (set_record_transitions(True), then info['primitive_transitions'])"
            )
        self._mask_fn = availability_function(self.env) if reports_action_masks(self.env) else None
        env_gammas = option_gammas(self.env)
        if env_gammas is not None and any(abs(g - self.gamma) > 1e-12 for g in env_gammas):
            raise ValueError(
                f"MPO: gamma={self.gamma} differs from the OptionEnv's gamma={env_gammas[0]} (the env's option_gamma); "
                "the option returns and the discounts gamma^k must use the learner's gamma"
            )

    def _on_setup_learn(self, reset_num_timesteps: bool, env_resets: bool) -> None:
        self._read_env_protocols()
        if reset_num_timesteps:
            self._executions = self._short_executions = 0
            self._warned_short_executions = False

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Set a new env (see SB3's ``set_env``); the option availability used by ``predict`` is read from it.

        :param env: the new environment
        :param force_reset: reset it at the next ``learn``
        """
        super().set_env(env, force_reset)
        self._read_env_protocols()

    # ------------------------------------------------------------------ acting with masks

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The policy's action(s), restricted to the available ones.

        :param observation: the observation(s)
        :param state: unused (no recurrent policy), passed through
        :param episode_start: unused, passed through
        :param deterministic: the most probable available action instead of a sample
        :param action_masks: bool [n_actions] or [n_envs, n_actions], True where available. None: when the model was
            trained on (or given with ``set_env``) an ``OptionEnv`` whose options define ``available(state)``, the masks
            are computed from the observations (option states) with it; else no mask
        :return: the action(s) and ``state``
        """
        if action_masks is None and self.use_action_masks:
            action_masks = self._masks_from_observations(observation)
        return self.policy.predict(observation, state, episode_start, deterministic, action_masks=action_masks)

    def _masks_from_observations(self, observation: Any) -> np.ndarray | None:
        if self._mask_fn is None or self._vec_normalize_env is not None or isinstance(observation, dict):
            if not getattr(self, "_warned_no_mask_fn", False):
                self._warned_no_mask_fn = True
                warnings.warn(
                    "MPO.predict: this model masks unavailable actions, but it has no OptionEnv with available(state) to "
                    "compute the masks from these observations: acting unmasked. Pass action_masks=..., or load the model "
                    "with env=... (MPO.load(path, env=env))",
                    stacklevel=3,
                )
            return None
        obs = np.asarray(observation)
        rows = obs.reshape(-1, obs.shape[-1]) if obs.ndim > 1 else obs.reshape(1, -1)
        masks = np.stack([np.asarray(self._mask_fn(row), dtype=bool) for row in rows])
        return masks if obs.ndim > 1 else masks[0]

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        if not self.use_action_masks:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        assert self.env is not None
        masks = get_action_masks(self.env).reshape(n_envs, -1).astype(bool)
        if self.num_timesteps < learning_starts:  # warm-up: uniform over the available actions
            actions = np.array([self.action_space.np_random.choice(np.flatnonzero(row)) for row in masks])
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            actions, _ = self.predict(self._last_obs, deterministic=False, action_masks=masks)
        self._pending_action_masks = masks
        return actions, actions

    def _before_store(self, replay_buffer: ReplayBuffer, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        if self.use_action_masks and isinstance(replay_buffer, (OptionReplayBuffer, OptionDictReplayBuffer)):
            replay_buffer.set_action_masks(self._pending_action_masks, self._next_action_masks(dones, infos))

    def _next_action_masks(self, dones: np.ndarray, infos: list[dict[str, Any]]) -> np.ndarray:
        """The masks at the states the step reached (the terminal states of finished episodes)."""
        if all("action_mask" in info for info in infos):  # OptionEnv reports the mask of the state reached
            return np.stack([np.asarray(info["action_mask"], dtype=bool) for info in infos])
        assert self.env is not None
        # Another maskable env: after the step its current state is s' except where the episode ended and reset; V(s')
        # of a terminal state is not used, and a time-limit truncation bootstraps with every action available.
        masks = get_action_masks(self.env).reshape(len(infos), -1).astype(bool)
        for i, done in enumerate(dones):
            if done:
                masks[i] = np.asarray(infos[i].get("action_mask", np.ones(masks.shape[1], dtype=bool)), dtype=bool)
        return masks

    # ------------------------------------------------------------------ duals

    @property
    def kl_dual(self) -> float:
        """Current M-step dual of KL(pi_target || pi) <= epsilon_kl (the papers' alpha)."""
        return float(dual_value(self.log_kl_dual.detach()))

    # the earlier names (``alpha`` is MO2's predictability weight): reading them warns, models saved with them load
    alpha = RenamedAttribute("kl_dual")
    log_alpha = RenamedAttribute("log_kl_dual")
    init_alpha = RenamedAttribute("init_kl_dual")

    # ------------------------------------------------------------------ training

    def _update_learning_rates(self, log: bool = True) -> None:
        progress = self._current_progress_remaining
        actor_lr, critic_lr = self.lr_schedule(progress), self.critic_lr_schedule(progress)
        for group in self.policy.optimizer.param_groups:
            if group.get("name") == "actor":
                group["lr"] = actor_lr
            elif group.get("name") == "critic":
                group["lr"] = critic_lr
        if log:
            self.logger.record("train/learning_rate", actor_lr)
            self.logger.record("train/critic_learning_rate", critic_lr)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """Run ``gradient_steps`` MPO updates (critic, policy and duals) on replay minibatches.

        Logs ``train/``: critic_loss, q_mean, eta, kl_dual (the M-step dual), kl (KL(pi_target || pi)), kl_q
        (KL(q || pi_target)), averaged over the steps, and actor_loss (SB3's name of the policy loss), entropy_q,
        entropy_pi, loss_temperature, loss_kl_dual of the last step.

        :param gradient_steps: number of updates
        :param batch_size: minibatch size
        """
        assert self.replay_buffer is not None
        self.policy.set_training_mode(True)
        self._update_learning_rates()
        # Guard against a zero_grad(set_to_none=True) from outside.
        for flat in (self.policy.flat_critic, self.policy.flat_actor):
            flat.bind_grads()
        stats: list[th.Tensor] = []
        diagnostics: dict[str, th.Tensor] | None = None
        done_steps = 0
        while done_steps < gradient_steps:
            # The buffer does not change during train() and the targets only at a target update, so the minibatches
            # of all steps up to the next target update are drawn at once (one index draw, one gather per field) and
            # the target networks evaluate several steps' rows per pass; the online networks step through them in order.
            n_steps = self._chunk_steps(gradient_steps - done_steps, batch_size)
            chunk = self.replay_buffer.sample(n_steps * batch_size, env=self._vec_normalize_env)
            # At most _TARGET_PASS_ROWS rows per target pass: larger passes ran slower (cache) at batch 256.
            pass_steps = max(1, _TARGET_PASS_ROWS // batch_size)
            for first in range(0, n_steps, pass_steps):
                last = min(n_steps, first + pass_steps)
                data = _slice_samples(chunk, slice(first * batch_size, last * batch_size))
                actions = data.actions.long().reshape(-1, 1)
                with th.no_grad():
                    target_logits, target_q, td_target = self._target_terms(data, actions)
                for i in range(last - first):
                    rows = slice(i * batch_size, (i + 1) * batch_size)
                    if isinstance(data.observations, dict):
                        obs = {key: value[rows] for key, value in data.observations.items()}
                    else:
                        obs = data.observations[rows]
                    last_step = done_steps + first + i == gradient_steps - 1
                    masks = None if data.action_masks is None else data.action_masks[rows]
                    step_stats, step_diagnostics = self._update(
                        obs, actions[rows], td_target[rows], target_logits[rows], target_q[rows], last_step, masks
                    )
                    stats.append(step_stats)
                    if last_step:
                        diagnostics = step_diagnostics
            done_steps += n_steps

        self._record_train_stats(_STAT_NAMES, stats)
        if diagnostics is not None:
            for name, tensor in diagnostics.items():
                self.logger.record(f"train/{_DIAGNOSTIC_NAMES.get(name, name)}", tensor.item())

    def _chunk_steps(self, remaining: int, batch_size: int) -> int:
        """Gradient steps whose minibatches are drawn together: up to the next target update, at most _MAX_CHUNK_ROWS rows."""
        to_target_update = self.target_update_interval - self._n_updates % self.target_update_interval
        return max(1, min(remaining, to_target_update, _MAX_CHUNK_ROWS // batch_size))

    def _target_terms(self, data: Any, actions: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Target actor and critic at s (for the E-step) and the TD targets (bootstrap at s'), for every row of ``data``."""
        # One pass of each target network over [s, s'].
        if isinstance(data.observations, dict):
            both: th.Tensor | dict[str, th.Tensor] = {
                key: th.cat([data.observations[key], data.next_observations[key]]) for key in data.observations
            }
        else:
            both = th.cat([data.observations, data.next_observations])
        target_logits, next_target_logits = self.actor_target(both).chunk(2)
        target_q, next_target_q = self.critic_target(both).chunk(2)
        discounts = data.discounts if getattr(data, "discounts", None) is not None else self.gamma
        td_target = intra_option_target(
            data.rewards,
            data.dones,
            discounts,
            next_target_q,
            next_target_logits,
            actions,
            data.betas if self.value_learning == "mdp" else None,
            next_action_masks=getattr(data, "next_action_masks", None),
        )
        return target_logits, target_q, td_target

    def _update(
        self,
        obs: th.Tensor | dict[str, th.Tensor],
        actions: th.Tensor,
        td_target: th.Tensor,
        target_logits: th.Tensor,
        target_q: th.Tensor,
        with_diagnostics: bool,
        action_masks: th.Tensor | None = None,
    ) -> tuple[th.Tensor, dict[str, th.Tensor] | None]:
        """One gradient step of critic, actor and duals (and the target update when due).

        ``action_masks`` (bool [B, A] or None) restricts pi, pi' and q to the actions available at s.

        :return: the step's ``_STAT_NAMES`` values (stacked) and, if ``with_diagnostics``, the policy diagnostics
        """
        q_values = self.critic(obs)
        q_taken = q_values.gather(1, actions)
        if self.critic_loss == "mse":
            critic_loss = 0.5 * F.mse_loss(q_taken, td_target)
        else:
            critic_loss = F.smooth_l1_loss(q_taken, td_target)

        with th.no_grad():
            temperature = dual_value(self.log_temperature).squeeze()
            kl_dual = dual_value(self.log_kl_dual).squeeze()
        mpo = categorical_mpo_update(
            self.actor(obs),
            target_logits,
            target_q,
            temperature,
            kl_dual,
            self.epsilon,
            self.epsilon_kl,
            diagnostics=with_diagnostics,
            action_masks=action_masks,
        )
        # Critic and actor share no parameters: one backward pass gives each its own gradient.
        loss = critic_loss + mpo.policy_surrogate
        for flat in (self.policy.flat_critic, self.policy.flat_actor):
            flat.grad.zero_()  # type: ignore[union-attr]
        loss.backward()
        th.nn.utils.clip_grad_norm_(self._online_params, self.max_grad_norm, foreach=True)
        # The duals' gradients in closed form (see losses.py), shape [1] like the parameters.
        set_dual_grad(self.log_temperature, mpo.grad_temperature)
        set_dual_grad(self.log_kl_dual, mpo.grad_kl_dual)
        self.policy.optimizer.step()
        clamp_duals([self.log_temperature, self.log_kl_dual])
        self._finish_gradient_step()
        stats = th.stack([critic_loss.detach(), q_values.detach().mean(), temperature, kl_dual, mpo.kl, mpo.kl_q])
        return stats, mpo.diagnostics

    def _update_target_networks(self) -> None:
        polyak_update(self._online_params, self._target_params, self.tau)
        polyak_update(self._batch_norm_stats, self._batch_norm_stats_target, 1.0)

    # ------------------------------------------------------------------ logging of option executions

    def _update_info_buffer(self, infos: list[dict[str, Any]], dones: np.ndarray | None = None) -> None:
        super()._update_info_buffer(infos, dones)
        durations = [int(info["option_duration"]) for info in infos if info.get("option_duration") is not None]
        for duration in durations:
            self.primitive_steps += duration
            self._count_execution(duration)
        self._add_option_durations(durations)

    def _count_execution(self, duration: int) -> None:
        """Count option executions; warn once per run when most of them do nothing (end within a step or two)."""
        self._executions += 1
        self._short_executions += duration < SHORT_EXECUTION_STEPS
        if self._warned_short_executions or self._executions % SHORT_EXECUTION_CHECK:
            return
        fraction = self._short_executions / self._executions
        if fraction > 0.5:
            self._warned_short_executions = True
            hint = (
                ""
                if self.use_action_masks
                else "; if some options cannot move in some states, define available(state) on the options so that MPO "
                "masks them"
            )
            warnings.warn(
                f"MPO: {fraction:.0%} of the {self._executions} option executions so far lasted fewer than "
                f"{SHORT_EXECUTION_STEPS} primitive steps: the controller mostly picks options that do nothing{hint}",
                stacklevel=2,
            )

    def dump_logs(self) -> None:
        """Write the logs, with the option durations, the fraction of short executions and the primitive step count
        when acting on an option env (one that reports ``info["option_duration"]``)."""
        if self._option_durations:
            self.logger.record("rollout/short_execution_fraction", self._short_executions / max(1, self._executions))
            self.logger.record("time/primitive_steps", self.primitive_steps, exclude="tensorboard")
        super().dump_logs()

    # ------------------------------------------------------------------ save / load

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "actor",
            "actor_target",
            "critic",
            "critic_target",
            "_online_params",
            "_target_params",
            "_batch_norm_stats",
            "_batch_norm_stats_target",
            "_mask_fn",
            "_pending_action_masks",
            "_warned_no_mask_fn",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer"]
        return state_dicts, ["log_temperature", "log_kl_dual"]
