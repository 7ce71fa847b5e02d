"""Online HO2 (Wulfmeier et al. 2021, "Data-efficient hindsight off-policy option learning") for continuous actions, as
an SB3 OffPolicyAlgorithm: the MO2 paper's "HO2 scratch" baseline (section 4, Figure 4; appendix B.2).

Acting is call-and-return in the primitive env (:mod:`sb3_mo2.ho2_online.policies`); the executing option is part of
the acting state, kept per env by the algorithm and reset at episode starts. Every gradient step draws B snippets of T
steps (:class:`~sb3_mo2.ho2_online.buffers.SnippetReplayBuffer`) and runs, with ``pi^H(o | h_t)`` from the forward
recursion of the MO2 paper's eqs. 1-2 (:func:`~sb3_mo2.options.inference.hindsight_option_posterior`):

- **Critic** (HO2 section 3, policy evaluation): ``Q(s_t, a_t, o_t)`` of the executed option, regressed on
  uncorrected ``n_steps``-step returns (default 5, as acme's MPO; no Retrace), for ``n_steps=1``
  ``y_t = r_t + gamma (1 - d_t) V'(h_{t+1})``, with the option-marginal value of the history reached,
  ``V'(h_{t+1}) = sum_o pi^H'(o | h_{t+1}) E_{a ~ pi^L'(. | s_{t+1}, o)} Q'(s_{t+1}, a, o)``; ``pi^H'(. | h_{t+1})`` is
  one more step of the recursion from ``pi^H'(. | h_t)`` (:func:`~sb3_mo2.ho2_online.losses.next_option_log_prior`), the
  expectation over options exact and the one over actions K samples per option. Primes: target networks.
- **Policy improvement** (HO2 section 3, MPO's E- and M-step on ``pi(a, o | h_t) = pi^H(o | h_t) pi^L(a | s_t, o)``,
  the MO2 paper's eq. 3): see :mod:`sb3_mo2.ho2_online.losses`. The online ``pi^H`` comes from the posterior over the
  replayed snippet, so pi^C, beta and (through the likelihoods of the earlier actions) pi^L of every step are trained
  at once, in hindsight.

Actions are stored as sampled; the env executes them clipped to the bounds, and the critic sees clipped actions.
The options' weights (``model.policy.options``) are an :class:`~sb3_mo2.options.policy.OptionPolicy`: ``save`` them
and they drive ``OptionEnv`` like the offline options.
"""

from __future__ import annotations

import time
import warnings
from typing import Any, ClassVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import polyak_update
from torch.profiler import record_function
from typing_extensions import Unpack

from sb3_mo2.common.checks import check_int
from sb3_mo2.common.duals import clamp_duals, dual_value, new_dual
from sb3_mo2.common.off_policy import OffPolicySettings, OptionOffPolicyAlgorithm, check_positive, fast_optimizer_kwargs
from sb3_mo2.ho2_online.buffers import SnippetReplayBuffer, SnippetSamples
from sb3_mo2.ho2_online.losses import e_step, ho2_policy_loss, masked_mean, next_option_log_prior, sample_option_actions
from sb3_mo2.ho2_online.policies import NO_OPTION, HO2Policy
from sb3_mo2.options.inference import hindsight_option_posterior
from sb3_mo2.options.networks import LowLevelNetwork

__all__ = ["HO2Online", "MlpPolicy"]

#: SB3's name of the policy for flat Box observations (the only one: the networks take a flat state)
MlpPolicy = HO2Policy

#: the ``train/`` values averaged over the gradient steps of one ``train`` call
_STAT_NAMES = (
    "critic_loss",
    "q_mean",
    "actor_loss",
    "eta",
    "kl_q",
    "alpha_options",
    "alpha_mean",
    "alpha_stddev",
    "kl_options",
    "kl_mean",
    "kl_stddev",
    "termination_prob",
    "controller_entropy",
    "pi_low_std",
    "snippet_steps",
)


class HO2Online(OptionOffPolicyAlgorithm):
    """Hindsight Off-policy Options, online, for Box actions (see the module docstring).

    Sources of the defaults: the MO2 paper (Salter et al. 2022) appendix A for the networks (``policy_kwargs``:
    (256, 256) ELU torsos, pi^C's 128-unit component layers, 4 options, the same module for Q) and its online table
    for the snippet length (appendix B.2: sequence length 10); acme's MPO (``GaussianPolicyLossConfig`` /
    ``CategoricalPolicyLossConfig``, ``MPOConfig``) for MPO's bounds, initial duals, the 5-step critic targets, the
    dual learning rate, the gradient clip and the periodic target copy (every 25 steps instead of acme's 100,
    measured), and its networks' initial std (0.7 of the unit box, ``policy_kwargs["init_std"]``). HO2's own table was
    not at hand when these were set; ``docs/ho2_online.md`` lists each value and its source.

    The amount of work per env step is set for a first run on one CPU core: ``HO2Online("MlpPolicy",
    "Pendulum-v1").learn(20_000)`` takes minutes (benchmarks/RESULTS.md, "HO2 from scratch at SAC's speed"). It is
    B = 32 snippets of T = 10 steps per gradient step (320 states, SAC's default batch of 256 in rows), K = 2 actions
    per option in the E-step (8 per state) and one gradient step every 2 env steps. The MO2 paper's online batch is
    B = 256 and acme's MPO draws 20 actions per state (``action_samples=5`` here, for 4 options).

    How the cost scales: a gradient step runs the option networks without gradient on the B T snippet states and the
    B states after each snippet's last step (the targets), and with backward (about three forward passes) on the B T
    states; the target critic on B (T + 1) M K (state, action) pairs, the critic with backward on B T. So a step is
    linear in B T, in K only through the target critic (with the paper's networks and M = 4 its pairs are ~20% of the
    step at K = 2, ~40% at K = 5), and below B ~ 32 the per-call overhead of the step's many small tensor operations
    starts to show. ``learn(n)`` runs ``(n - learning_starts) * gradient_steps / train_freq`` steps beside the n env
    steps (acting runs in numpy, a small part). Measured on one core of a shared 2-core machine (benchmarks/RESULTS.md):
    a step at the defaults takes ~60 ms of CPU on Pendulum and at the ant's shapes, 0.37-0.40 of SAC's update rate on
    the same 320 rows; at B = 256 330-380 ms (K = 2, 0.36-0.38 of SAC's) and 440-460 ms (K = 5, 0.26-0.28);
    ``torch_compile=True`` saves 6% at the defaults and 20% at B = 256, after a compile of about a minute.

    :param policy: ``"MlpPolicy"`` or an :class:`~sb3_mo2.ho2_online.policies.HO2Policy` subclass (``"MultiInputPolicy"``
        and ``"CnnPolicy"`` are refused with a hint: the networks take a flat Box state)
    :param env: the environment (a Box observation, a bounded Box action space)
    :param learning_rate: Adam learning rate of the options and the critic (the MO2 paper's option rate, 3e-4)
    :param trajectory_length: steps per snippet, T (the MO2 paper's online table: 10)
    :param action_samples: K, the actions drawn per option and state in the E-step and for V' (4 x 2 = 8; acme's 20
        per state is 5 here)
    :param epsilon: E-step bound on ``KL(q || pi')`` (acme / MPO: 0.1)
    :param epsilon_options: bound on ``KL(pi^H' || pi^H)`` per history (acme's categorical ``epsilon_policy``: 2.5e-3)
    :param epsilon_mean: bound on the mean part of pi^L's KL, per action dimension (acme: 2.5e-3)
    :param epsilon_stddev: bound on its covariance part, per action dimension (acme: 1e-6)
    :param per_dim_constraining: one mean / covariance dual per action dimension (acme's default) instead of one each
    :param init_temperature: initial eta (acme: softplus(10))
    :param init_alpha_options: initial dual of the pi^H bound (acme's categorical starts its raw dual at 3, softplus(3) = 3.05)
    :param init_alpha_mean: initial mean duals (acme: softplus(10))
    :param init_alpha_stddev: initial covariance duals (acme: softplus(1000))
    :param torch_compile: compile the update's network passes with ``torch.compile`` (:meth:`HO2Policy.compile_networks
        <sb3_mo2.ho2_online.policies.HO2Policy.compile_networks>`; the first update compiles, about a minute on a CPU
        core, and falls back to eager with a warning where compiling fails). Measured 1.06x faster updates at the
        defaults and 1.2x at B = 256 (benchmarks/RESULTS.md), so it pays for long runs only. A compiled run is
        reproducible by seed, but not bit for bit the eager run
    :param _init_setup_model: build the networks at construction
    :param kwargs: Stable-Baselines3's settings (:class:`~sb3_mo2.common.off_policy.OffPolicySettings`, checked there),
        as keywords. HO2Online's defaults: ``batch_size=32`` snippets per gradient step, B (the MO2 paper's online
        table: 256; 32 is sized for one CPU core, see above); ``train_freq=2`` (with one gradient step, 16 snippets per
        env step, half acme's ``samples_per_insert`` of 32); ``target_update_interval=25`` with ``tau=1.0`` (acme: 100;
        25 learnt Pendulum-v1 five times faster, greedy return -125 against -618 after 10k steps, benchmarks/RESULTS.md
        "HO2 from scratch"); ``n_steps=5``, the steps per critic target within a snippet (acme's MPO: 5-step
        transitions; 1: TD(0)): uncorrected n-step returns, cut at the snippet's end and at episode ends (``n_step``:
        its deprecated name, warns). The others are :data:`~sb3_mo2.common.off_policy.SHARED_DEFAULTS`
        (``buffer_size=1_000_000`` steps, ``learning_starts=1000`` steps acting with the initial options,
        ``gamma=0.99``, ``gradient_steps=1``, ``dual_learning_rate=1e-2``, ``max_grad_norm=40`` for the options and
        the critic each, ...). ``replay_buffer_class`` must be
        :class:`~sb3_mo2.ho2_online.buffers.SnippetReplayBuffer` or a subclass (None: it); ``policy_kwargs`` go to
        :class:`~sb3_mo2.ho2_online.policies.HO2Policy` (``num_options``, ``net_arch``, ``critic_net_arch``, ...)
    """

    policy: HO2Policy
    replay_buffer: SnippetReplayBuffer
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MlpPolicy}
    default_settings: ClassVar[OffPolicySettings] = {
        "batch_size": 32,
        "train_freq": 2,
        "target_update_interval": 25,
        "n_steps": 5,
    }

    def __init__(
        self,
        policy: str | type[HO2Policy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 3e-4,
        *,
        trajectory_length: int = 10,
        action_samples: int = 2,
        epsilon: float = 0.1,
        epsilon_options: float = 2.5e-3,
        epsilon_mean: float = 2.5e-3,
        epsilon_stddev: float = 1e-6,
        per_dim_constraining: bool = True,
        init_temperature: float = 10.0,
        init_alpha_options: float = 3.0,
        init_alpha_mean: float = 10.0,
        init_alpha_stddev: float = 1000.0,
        torch_compile: bool = False,
        _init_setup_model: bool = True,
        **kwargs: Unpack[OffPolicySettings],
    ) -> None:
        super().__init__(policy, env, learning_rate, (spaces.Box,), **kwargs)
        (
            self.epsilon,
            self.epsilon_options,
            self.epsilon_mean,
            self.epsilon_stddev,
            self.init_temperature,
            self.init_alpha_options,
            self.init_alpha_mean,
            self.init_alpha_stddev,
        ) = check_positive(
            "HO2Online",
            epsilon=epsilon,
            epsilon_options=epsilon_options,
            epsilon_mean=epsilon_mean,
            epsilon_stddev=epsilon_stddev,
            init_temperature=init_temperature,
            init_alpha_options=init_alpha_options,
            init_alpha_mean=init_alpha_mean,
            init_alpha_stddev=init_alpha_stddev,
        ).values()
        self.trajectory_length = int(check_int("HO2Online: trajectory_length", trajectory_length, minimum=1))
        self.action_samples = int(check_int("HO2Online: action_samples", action_samples, minimum=1))
        self.per_dim_constraining = bool(per_dim_constraining)
        if not isinstance(torch_compile, (bool, np.bool_)):
            raise ValueError(f"HO2Online: torch_compile must be True or False, got {torch_compile!r}")
        self.torch_compile = bool(torch_compile)
        #: seconds the first compiled update took (mostly the compile); None before it, without torch_compile or after a
        #: failed compile
        self.compile_seconds: float | None = None
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        if policy_name in ("MultiInputPolicy", "CnnPolicy"):
            raise ValueError(
                f"HO2Online has no {policy_name}: its options and critic take a flat Box state ('MlpPolicy'). For dict "
                "observations flatten them (gymnasium.wrappers.FlattenObservation), or on the goal-conditioned mazes use "
                "the option state, sb3_mo2.ho2_online.OptionStateObservation (as the transfer harness does)"
            )
        return super()._get_policy_from_name(policy_name)

    def _setup_model(self) -> None:
        self._rename_saved_attributes()
        if not isinstance(self.observation_space, spaces.Box) or len(self.observation_space.shape) != 1:
            raise ValueError(
                f"HO2Online needs a flat Box observation space, got {self.observation_space}; for the goal-conditioned "
                "mazes wrap the env in sb3_mo2.ho2_online.OptionStateObservation (the option state, as OptionEnv)"
            )
        if self.replay_buffer_class is None:
            self.replay_buffer_class = SnippetReplayBuffer
        if not issubclass(self.replay_buffer_class, SnippetReplayBuffer):
            raise ValueError("HO2Online needs a SnippetReplayBuffer (leave replay_buffer_class=None)")
        super()._setup_model()
        num_dims = self.action_space.shape[0] if self.per_dim_constraining else 1  # type: ignore[index]
        self.log_temperature = new_dual(self.init_temperature, 1, self.device)
        self.log_alpha_options = new_dual(self.init_alpha_options, 1, self.device)
        self.log_alpha_mean = new_dual(self.init_alpha_mean, num_dims, self.device)
        self.log_alpha_stddev = new_dual(self.init_alpha_stddev, num_dims, self.device)
        adam = fast_optimizer_kwargs(th.optim.Adam, None)
        self.dual_optimizer = th.optim.Adam(self._duals, lr=self.dual_learning_rate, **adam)
        self._current_options = np.full(self.n_envs, NO_OPTION, dtype=np.int64)
        self._segment_steps = np.zeros(self.n_envs, dtype=np.int64)
        self._pending_options: np.ndarray | None = None
        self._predict_options: np.ndarray | None = None
        self._compile_pending = self.torch_compile
        if self.torch_compile:
            self.policy.compile_networks()

    @property
    def _duals(self) -> list[th.Tensor]:
        return [self.log_temperature, self.log_alpha_options, self.log_alpha_mean, self.log_alpha_stddev]

    def _on_setup_learn(self, reset_num_timesteps: bool, env_resets: bool) -> None:
        if env_resets:  # every env's next step starts an episode (and a new option)
            self._current_options = np.full(self.n_envs, NO_OPTION, dtype=np.int64)
            self._segment_steps = np.zeros(self.n_envs, dtype=np.int64)
            self.replay_buffer.start_new_episodes()

    # ------------------------------------------------------------------ acting

    def _action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self.action_space.low, self.action_space.high  # type: ignore[attr-defined]

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> tuple[np.ndarray, np.ndarray]:
        # Warm-up steps act with the (initial) options too: the replay needs their executing options.
        actions, options, new_execution = self.policy.act_numpy(self._last_obs, self._current_options)  # type: ignore[arg-type]
        low, high = self._action_bounds()
        switched = np.flatnonzero(new_execution & (self._current_options != NO_OPTION))
        self._add_option_durations(int(steps) for steps in self._segment_steps[switched])
        self._segment_steps[switched] = 0
        self._pending_options = options
        return np.clip(actions, low, high), actions

    def _before_store(self, replay_buffer: ReplayBuffer, dones: np.ndarray, infos: list[dict[str, Any]]) -> None:
        assert self._pending_options is not None
        replay_buffer.set_pending_options(self._pending_options)  # type: ignore[attr-defined]

    def _after_store(self, dones: np.ndarray) -> None:
        assert self._pending_options is not None
        self._segment_steps += 1
        done = np.asarray(dones, dtype=bool)
        self._add_option_durations(int(steps) for steps in self._segment_steps[done])
        self._segment_steps[done] = 0
        self._current_options = np.where(done, NO_OPTION, self._pending_options)
        self._pending_options = None

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Call-and-return actions; the executing option is the recurrent state (SB3's recurrent convention).

        :param observation: the state(s), ``[D]`` or ``[n_envs, D]`` (a flat Box; no dict observations)
        :param state: ``(options,)`` as returned by the previous call (int [n_envs]; -1 where a new episode starts).
            None: the options of this model's previous ``predict`` call with as many envs (none before it)
        :param episode_start: bool [n_envs], True where the observation is an episode's first: a new option is chosen
            there. Pass it as SB3's ``evaluate_policy`` does; without it, an option runs on across episodes
        :param deterministic: terminate when beta >= 0.5, choose pi^C's most probable option, act with pi^L's mean
        :return: the action(s), clipped to the bounds, and the new state ``(options,)``
        """
        obs = np.asarray(observation, dtype=np.float32)
        vectorized = obs.ndim > 1
        obs = obs.reshape(-1, self.policy.state_dim)
        n = obs.shape[0]
        if state is not None:
            options = np.asarray(state[0], dtype=np.int64).reshape(n).copy()
        elif self._predict_options is not None and len(self._predict_options) == n:
            options = self._predict_options.copy()
        else:
            options = np.full(n, NO_OPTION, dtype=np.int64)
        if episode_start is not None:
            options[np.asarray(episode_start, dtype=bool).reshape(n)] = NO_OPTION
        actions, new_options, _ = self.policy.act_numpy(obs, options, deterministic)
        low, high = self._action_bounds()
        actions = np.clip(actions, low, high)
        self._predict_options = new_options
        if not vectorized:
            actions = actions.squeeze(axis=0)
        return actions, (new_options.copy(),)

    # ------------------------------------------------------------------ training

    def train(self, gradient_steps: int, batch_size: int = 256) -> None:
        """Run ``gradient_steps`` HO2 updates (critic, options, duals) on snippets of ``trajectory_length`` steps.

        Logs ``train/``: critic_loss, q_mean, actor_loss (the M-step cross-entropy), eta, kl_q (the E-step's realised
        KL), the M-step duals and KLs (alpha_options / kl_options for pi^H; alpha_mean, alpha_stddev, kl_mean,
        kl_stddev for pi^L, averaged over action dimensions), termination_prob (the switch probability
        ``beta(s_t | h_t)`` of the recursion, eq. 1, after each snippet's first step), controller_entropy (of pi^C),
        pi_low_std (mean pi^L std) and snippet_steps (valid steps per snippet), averaged over the steps.

        :param gradient_steps: number of updates
        :param batch_size: snippets per update
        """
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.policy.optimizer, self.policy.critic_optimizer])
        stats = []
        for _ in range(gradient_steps):
            with record_function("ho2/sample_snippets"):
                data = self.replay_buffer.sample_snippets(batch_size, self.trajectory_length, env=self._vec_normalize_env)
            stats.append(self._first_compiled_update(data) if self._compile_pending else self._update(data))
            self._finish_gradient_step()
        self._record_train_stats(_STAT_NAMES, stats)

    def _update_target_networks(self) -> None:
        polyak_update(self.policy.options.parameters(), self.policy.options_target.parameters(), self.tau)
        polyak_update(self.policy.critic.parameters(), self.policy.critic_target.parameters(), self.tau)
        polyak_update(self.policy.options.buffers(), self.policy.options_target.buffers(), 1.0)

    def _first_compiled_update(self, data: SnippetSamples) -> th.Tensor:
        """The first update with ``torch_compile`` (it compiles); where compiling fails, warn and run it eagerly with the
        random draws the failed attempt made (every compiled pass runs before the optimiser steps)."""
        device_rng = th.cuda.get_rng_state(self.device) if self.device.type == "cuda" else None
        cpu_rng = th.get_rng_state()
        start = time.perf_counter()
        try:
            stats = self._update(data)
        except Exception as exc:  # whatever the compiler raises, the update can run eagerly
            self.policy.uncompile_networks()
            warnings.warn(
                f"HO2Online torch_compile: the first compiled update failed ({type(exc).__name__}: {str(exc)[:200]}); "
                "training eagerly",
                stacklevel=3,
            )
            th.set_rng_state(cpu_rng)
            if device_rng is not None:
                th.cuda.set_rng_state(device_rng, self.device)
            stats = self._update(data)
        else:
            self.compile_seconds = time.perf_counter() - start
            if self.verbose >= 1:
                print(f"HO2Online torch_compile: the first update (compiling the networks) took {self.compile_seconds:.1f} s")
        self._compile_pending = False
        return stats

    def _n_step_targets(self, one_step: th.Tensor, rewards: th.Tensor, last: th.Tensor) -> th.Tensor:
        """n-step targets within each snippet's valid prefix: ``y_t = sum_{i < h - 1} gamma^i r_{t+i} + gamma^(h-1)
        y1_{t+h-1}`` with ``h = min(n, last - t + 1)`` and ``y1`` the one-step targets (uncorrected, as acme's and SB3's
        n-step returns; only the last valid step of a snippet can end its episode).

        :param one_step: ``[B, T]`` ``r_t + gamma (1 - d_t) V'(h_{t+1})``
        :param rewards: ``[B, T]``
        :param last: ``[B]`` the last valid step of each snippet
        """
        if self.n_steps == 1:
            return one_step
        batch, steps = rewards.shape
        horizon = (last.unsqueeze(1) - th.arange(steps, device=rewards.device) + 1).clamp(1, self.n_steps)  # [B, T]
        pad = rewards.new_zeros(batch, self.n_steps)
        rewards_pad, one_step_pad = th.cat([rewards, pad], dim=1), th.cat([one_step, pad], dim=1)
        targets = th.zeros_like(rewards)
        for i in range(self.n_steps):
            shifted_r, shifted_y = rewards_pad[:, i : i + steps], one_step_pad[:, i : i + steps]
            term = th.where(i < horizon - 1, shifted_r, th.where(horizon - 1 == i, shifted_y, th.zeros_like(shifted_r)))
            targets = targets + self.gamma**i * term
        return targets

    def _update(self, data: SnippetSamples) -> th.Tensor:
        """One gradient step of critic, options and duals on a snippet batch; returns the ``_STAT_NAMES`` values.

        Every network runs once per update on all rows it needs (B T snippet states, plus B next states for the
        targets), batched over options and action samples; the posterior's sequential loop runs in the compiled
        kernels of :mod:`sb3_mo2.options.recursion_loops` on CPU tensors. The phases are ``record_function`` ranges
        (``ho2/...``) for ``torch.profiler`` (``benchmarks/bench_ho2_online.py profile``).
        """
        policy = self.policy
        mask = data.mask
        obs, actions = data.observations, data.actions
        batch, steps = mask.shape
        rows = th.arange(batch, device=mask.device)
        last = mask.sum(-1) - 1  # the last valid step of each snippet (the mask is a prefix)
        snippet_rows = batch * steps

        def snippet(x: th.Tensor) -> th.Tensor:
            return x[:snippet_rows].unflatten(0, (batch, steps))

        with th.no_grad():
            with record_function("ho2/target_networks"):
                # One target pass over the B T states s_t and the B states reached by each snippet's last valid step
                # (the terminal one at an episode's end): the networks, the E-step's K samples per option (one draw)
                # and their target values Q'(s, a_{o,k}, o).
                states = th.cat([obs.reshape(snippet_rows, -1), data.next_observations[rows, last]])
                controller_all, termination_all, mean_all, log_std_all = policy.update_heads(policy.options_target, states)
                sampled_all = sample_option_actions(mean_all, log_std_all, self.action_samples)  # [B T + B, M, K, A]
                q_all = policy.update_target_values(states, policy.clip_actions(sampled_all))  # [B T + B, M, K]
            with record_function("ho2/target_posterior_and_td"):
                target_mean, target_log_std, sampled, q_sampled = map(snippet, (mean_all, log_std_all, sampled_all, q_all))
                target_low = policy.options_target.low_level
                assert isinstance(target_low, LowLevelNetwork)  # HO2Online: Box actions, a Gaussian pi^L
                target_lp = target_low.log_prob_from_params(actions.unsqueeze(-2), target_mean, target_log_std)
                target_log_prior = hindsight_option_posterior(
                    target_lp, snippet(controller_all), snippet(termination_all)
                ).log_prior
                # Within a snippet's episode s_{t+1} is the next row, whose pi^H'(. | h_{t+1}) the posterior already
                # holds, so the bootstrap of step t is the next row's V'(h_{t+1}); only the last valid step needs the
                # recursion's next step, at its own next state.
                values = (target_log_prior.exp() * q_sampled.mean(-1)).sum(-1)  # [B, T]: V'(h_t)
                last_prior = next_option_log_prior(
                    target_log_prior[rows, last],
                    target_lp[rows, last],
                    termination_all[snippet_rows:],
                    controller_all[snippet_rows:],
                )
                next_value = th.cat([values[:, 1:], values.new_zeros(batch, 1)], dim=1)
                next_value[rows, last] = (last_prior.exp() * q_all[snippet_rows:].mean(-1)).sum(-1)
                one_step = data.rewards + self.gamma * (1.0 - data.dones) * next_value
                td_target = self._n_step_targets(one_step, data.rewards, last)

        with record_function("ho2/e_step"):
            temperature = dual_value(self.log_temperature).squeeze()
            weights, loss_temperature, kl_q = e_step(q_sampled, target_log_prior, temperature, self.epsilon, mask)

        with record_function("ho2/critic"):
            q_all_taken = policy.update_q_values(obs, policy.clip_actions(actions))
            q_taken = q_all_taken.gather(-1, data.options.unsqueeze(-1)).squeeze(-1)
            critic_loss = 0.5 * masked_mean((q_taken - td_target) ** 2, mask)

        with record_function("ho2/online_networks"):
            controller_logits, termination_logits, mean, log_std = policy.update_heads(policy.options, obs)
        with record_function("ho2/online_posterior"):
            low = policy.options.low_level
            assert isinstance(low, LowLevelNetwork)  # HO2Online: Box actions, a Gaussian pi^L
            log_pi_low = low.log_prob_from_params(actions.unsqueeze(-2), mean, log_std)
            posterior = hindsight_option_posterior(log_pi_low, controller_logits, termination_logits)
        with record_function("ho2/m_step"):
            alpha_options = dual_value(self.log_alpha_options).squeeze()
            m_step = ho2_policy_loss(
                posterior.log_prior,
                mean,
                log_std,
                target_log_prior,
                target_mean,
                target_log_std,
                sampled,
                weights,
                mask,
                alpha_options,
                dual_value(self.log_alpha_mean),
                dual_value(self.log_alpha_stddev),
                self.epsilon_options,
                self.epsilon_mean,
                self.epsilon_stddev,
            )

        with record_function("ho2/backward"):
            policy.optimizer.zero_grad(set_to_none=True)
            policy.critic_optimizer.zero_grad(set_to_none=True)
            self.dual_optimizer.zero_grad(set_to_none=True)
            # the four parts share no parameters: one backward pass gives each its own gradient
            (critic_loss + m_step.loss + m_step.loss_duals + loss_temperature).backward()
        with record_function("ho2/optimizer_steps"):
            th.nn.utils.clip_grad_norm_(policy.options.parameters(), self.max_grad_norm)
            th.nn.utils.clip_grad_norm_(policy.critic.parameters(), self.max_grad_norm)
            policy.optimizer.step()
            policy.critic_optimizer.step()
            self.dual_optimizer.step()
            policy.mark_weights_changed()
            clamp_duals(self._duals)

        with th.no_grad(), record_function("ho2/statistics"):
            controller_log_probs = th.log_softmax(controller_logits, dim=-1)
            return th.stack(
                [
                    critic_loss.detach(),
                    masked_mean(q_taken.detach(), mask),
                    m_step.cross_entropy,
                    temperature.detach(),
                    kl_q,
                    alpha_options.detach(),
                    dual_value(self.log_alpha_mean).mean(),
                    dual_value(self.log_alpha_stddev).mean(),
                    m_step.kl_options,
                    m_step.kl_mean.mean(),
                    m_step.kl_stddev.mean(),
                    # beta(s_t | h_t): beta(s_t, o_{t-1}) under the previous step's option distribution
                    masked_mean(posterior.init_prob[:, 1:], mask[:, 1:]),
                    masked_mean(-(controller_log_probs.exp() * controller_log_probs).sum(-1), mask),
                    masked_mean(log_std.exp().mean((-2, -1)), mask),
                    mask.float().sum(-1).mean(),
                ]
            )

    # ------------------------------------------------------------------ save / load

    def _excluded_save_params(self) -> list[str]:
        excluded = ["dual_optimizer", "_pending_options", "_predict_options", "_compile_pending"]
        return [*super()._excluded_save_params(), *excluded]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts = ["policy", "policy.optimizer", "policy.critic_optimizer", "dual_optimizer"]
        return state_dicts, ["log_temperature", "log_alpha_options", "log_alpha_mean", "log_alpha_stddev"]
