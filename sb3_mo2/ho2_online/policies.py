"""The networks of online HO2: the options (pi^C, pi^L, beta), an option critic Q(s, a, o), their targets, and acting.

The options are the package's :class:`~sb3_mo2.options.policy.OptionPolicy` (the MO2 paper's appendix A: MLP torsos
(256, 256) with ELU, pi^C with a 128-unit component layer per option, one pi^L torso per option, M = 4), so that a
trained agent's options are an options file like the offline ones (``model.policy.options.save(path)``). The critic is
the same feed-forward module (appendix A lists Q among them) on ``concat(s, a)`` with one output per option.

Acting is call-and-return (the model of eqs. 1-2): at an episode's first step ``o ~ pi^C(. | s)``; later the executing
option terminates with probability ``beta(s, o)`` and, if it does, ``o ~ pi^C(. | s)`` (it may pick the same option
again); then ``a ~ pi^L(. | s, o)``. With ``deterministic=True`` the option terminates when ``beta >= 0.5``, the new one
is pi^C's most probable and the action is pi^L's mean. Actions are returned as sampled; the caller clips them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any, cast

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_mo2.common.off_policy import fast_optimizer_kwargs
from sb3_mo2.options.networks import LowLevelNetwork, _BatchedLinear, mlp
from sb3_mo2.options.policy import OptionPolicy

__all__ = ["HO2Policy", "OptionCritic", "paper_option_heads"]

#: the executing-option value of an env whose next step starts an episode (a new option is chosen there)
NO_OPTION = -1


#: the most (state, sampled action) rows :meth:`OptionCritic.option_values` sends through the network at once
CRITIC_CHUNK_ROWS = 8192


def _mlp_forward(linears: Sequence[nn.Linear], x: th.Tensor, final_linear: bool) -> th.Tensor:
    """The option networks' ``mlp`` (Linear + ELU per hidden layer) on rows ``[N, in]``, for the update's large batches.

    Each layer is ``addmm(b, x, W^T)``: the same values as ``nn.Linear``, but autograd then forms the weight gradient as
    ``x^T g``, which MKL computes many times faster than ``nn.Linear``'s ``g^T x`` when the input has a few columns (a
    state). ELU runs in place on the layer's fresh output (autograd keeps ELU's output, not its input).

    :param linears: the layers in order
    :param x: ``[N, in]``
    :param final_linear: the last layer is a linear output (no ELU after it)
    """
    for i, layer in enumerate(linears):
        x = th.addmm(layer.bias, x, layer.weight.t())
        if not (final_linear and i == len(linears) - 1):
            x = F.elu(x, inplace=True)
    return x


def _is_paper_structure(options: OptionPolicy) -> bool:
    """Whether ``options`` has the paper's pi^L (one torso per option, a learned std, all state dims), as HO2Policy
    builds it: the structure :func:`paper_option_heads` computes."""
    low = options.low_level
    return low.torso == "separate" and low.std_mode == "learned" and low.input_dims is None


def paper_option_heads(options: OptionPolicy, states: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
    """pi^C, beta and pi^L of the paper's option networks at ``states`` ``[..., D]``: the modules' function, batched.

    Equal to the modules' forward (:class:`~sb3_mo2.options.networks.ControllerNetwork`, ``TerminationNetwork`` and
    ``LowLevelNetwork`` with ``torso="separate"``, ``std_mode="learned"``) up to float rounding, computed with
    :func:`_mlp_forward`'s layers and pi^L's M torsos as batched matmuls from the first layer on (its ``[M H, D]``
    weight read as M ``[D, H]`` blocks), so that every pi^L activation is a contiguous ``[M, N, H]`` block.

    :return: pi^C logits, beta logits ``[..., M]``, pi^L mean and log-std ``[..., M, A]``
    """
    lead = states.shape[:-1]
    x = options.normalizer(states).reshape(-1, states.shape[-1])
    # the paper's structure (_is_paper_structure) is a Gaussian pi^L with one torso per option
    controller, low = options.controller, cast(LowLevelNetwork, options.low_level)
    num_options, action_dim = low.num_options, low.action_dim
    h = _mlp_forward([m for m in controller.torso if isinstance(m, nn.Linear)], x, final_linear=False)
    components = F.elu(th.addmm(controller.components.bias, h, controller.components.weight.t()), inplace=True)
    components = components.unflatten(-1, (num_options, controller.component_size))
    controller_logits = (components * controller.head_weight).sum(-1) + controller.head_bias
    termination = [m for m in options.termination.net if isinstance(m, nn.Linear)]
    termination_logits = _mlp_forward(termination, x, final_linear=True)
    width = low.first.weight.shape[0] // num_options
    first_weight = low.first.weight.view(num_options, width, -1).transpose(1, 2)  # [M, D, H]
    h = th.baddbmm(low.first.bias.view(num_options, 1, width), x.expand(num_options, *x.shape), first_weight)
    h = F.elu(h, inplace=True)  # [M, N, H]
    for layer in cast("Iterable[_BatchedLinear]", low.hidden):
        h = F.elu(th.baddbmm(layer.bias, h, layer.weight), inplace=True)
    out = th.baddbmm(low.out.bias, h, low.out.weight).transpose(0, 1)  # [N, M, 2 A]
    mean = th.tanh(out[..., :action_dim]) * (low.mean_range * low.action_scale) + low.action_bias
    log_std = low.log_std_min + (low.log_std_max - low.log_std_min) * th.sigmoid(out[..., action_dim:])
    return (
        controller_logits.reshape(*lead, num_options),
        termination_logits.reshape(*lead, num_options),
        mean.reshape(*lead, num_options, action_dim),
        log_std.reshape(*lead, num_options, action_dim),
    )


class OptionCritic(nn.Module):
    """``Q(s, a, o)`` for all M options at once: an MLP on ``concat(s, a)`` with M outputs.

    :param state_dim: D
    :param action_dim: A
    :param num_options: M
    :param net_arch: hidden layers (ELU)
    """

    def __init__(self, state_dim: int, action_dim: int, num_options: int, net_arch: Sequence[int]) -> None:
        super().__init__()
        self.num_options = num_options
        self.state_dim = state_dim
        self.net = mlp(state_dim + action_dim, list(net_arch), num_options)

    def _linears(self) -> list[nn.Linear]:
        return [m for m in self.net if isinstance(m, nn.Linear)]

    def forward(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``Q(s, a, .)``: states ``[..., D]``, actions ``[..., A]`` -> ``[..., M]``."""
        x = th.cat([states, actions], dim=-1)
        return _mlp_forward(self._linears(), x.reshape(-1, x.shape[-1]), final_linear=True).reshape(*x.shape[:-1], -1)

    def option_values(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """``Q(s, a_{o,k}, o)``, K actions per option: states ``[..., D]``, actions ``[..., M, K, A]`` -> ``[..., M, K]``.

        The same function as :meth:`forward` on ``concat(s, a_{o,k})``, evaluated for the M K actions of a state at once:
        the first layer is split by input, ``W [s; a] + b = (W_s s + b) + W_a a``, so its state part is computed once
        per state instead of once per action, and the rows go through in chunks of at most :data:`CRITIC_CHUNK_ROWS`
        (the target critic's M K rows per state are the update's largest activations; in chunks they stay in cache).
        """
        lead = states.shape[:-1]
        num_options, num_samples, action_dim = actions.shape[-3:]
        flat_states = states.reshape(-1, self.state_dim)
        flat_actions = actions.reshape(flat_states.shape[0], num_options * num_samples, action_dim)
        first, *rest = self._linears()
        w_state, w_action = first.weight[:, : self.state_dim], first.weight[:, self.state_dim :]
        chunk = max(1, CRITIC_CHUNK_ROWS // (num_options * num_samples))
        pieces = []
        for start in range(0, flat_states.shape[0], chunk):
            state_part = th.addmm(first.bias, flat_states[start : start + chunk], w_state.t())  # [n, H]
            h = th.matmul(flat_actions[start : start + chunk], w_action.t()).add_(state_part.unsqueeze(1))  # [n, M K, H]
            q_all = _mlp_forward(rest, F.elu(h, inplace=True).flatten(0, 1), final_linear=True)  # [n M K, M]
            # the value under the option that drew the action: entry [o, k, o]
            q_all = q_all.view(-1, num_options, num_samples, num_options)
            pieces.append(q_all.diagonal(dim1=-3, dim2=-1).transpose(-1, -2))
        values = pieces[0] if len(pieces) == 1 else th.cat(pieces)
        return values.reshape(*lead, num_options, num_samples)


class HO2Policy(BasePolicy):
    """Options, option critic and their target copies for :class:`~sb3_mo2.ho2_online.HO2Online`.

    :param observation_space: a Box of states
    :param action_space: a bounded Box of actions
    :param lr_schedule: the learning rate schedule (options and critic)
    :param num_options: M (the MO2 paper: 4)
    :param net_arch: hidden layers of pi^C, pi^L and beta (the MO2 paper: (256, 256))
    :param critic_net_arch: hidden layers of the critic (None: ``net_arch``)
    :param controller_component_size: width of pi^C's per-option component layer (the MO2 paper: 128)
    :param std_min: floor of pi^L's standard deviation
    :param std_max: ceiling of pi^L's standard deviation
    :param init_std: pi^L's initial standard deviation as a fraction of the action bounds' half-width (acme's MPO
        networks start at 0.7 of the unit box; None: the option networks' own start, the geometric middle of
        ``[std_min, std_max]``). Under MPO's covariance bound the std moves slowly, so its start sets the exploration
    :param state_mean: per-dimension state mean for the option networks' input normalisation (None: none)
    :param state_std: per-dimension state std for it
    :param optimizer_class: the optimizer of options and critic
    :param optimizer_kwargs: its keyword arguments (Adam's fastest implementation is added where they choose none,
        :func:`~sb3_mo2.common.off_policy.fast_optimizer_kwargs`)
    """

    #: the action space's bounds (buffers registered in _build)
    action_low: th.Tensor
    action_high: th.Tensor

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        num_options: int = 4,
        net_arch: Sequence[int] = (256, 256),
        critic_net_arch: Sequence[int] | None = None,
        controller_component_size: int = 128,
        std_min: float = 0.01,
        std_max: float = 2.0,
        init_std: float | None = 0.7,
        state_mean: Sequence[float] | None = None,
        state_std: Sequence[float] | None = None,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 1:
            raise ValueError(f"HO2Policy needs a flat Box observation space, got {observation_space}")
        if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
            raise ValueError(f"HO2Policy needs a flat Box action space, got {action_space}")
        if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
            raise ValueError("HO2Policy needs finite action bounds (pi^L's mean is scaled into them)")
        super().__init__(
            observation_space,
            action_space,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=False,
        )
        self.num_options = int(num_options)
        self.net_arch = [int(w) for w in net_arch]
        self.critic_net_arch = None if critic_net_arch is None else [int(w) for w in critic_net_arch]
        self.controller_component_size = int(controller_component_size)
        self.std_min = float(std_min)
        self.std_max = float(std_max)
        self.init_std = None if init_std is None else float(init_std)
        self.state_mean = None if state_mean is None else [float(x) for x in state_mean]
        self.state_std = None if state_std is None else [float(x) for x in state_std]
        self.state_dim = int(observation_space.shape[0])
        self.action_dim = int(action_space.shape[0])
        self._compiled: dict[str, Any] | None = None
        self._build(lr_schedule)

    def _make_options(self) -> OptionPolicy:
        return OptionPolicy(
            self.state_dim,
            self.action_dim,
            self.action_space.low,  # type: ignore[attr-defined]
            self.action_space.high,  # type: ignore[attr-defined]
            num_options=self.num_options,
            net_arch=self.net_arch,
            controller_component_size=self.controller_component_size,
            std_min=self.std_min,
            std_max=self.std_max,
            state_mean=self.state_mean,
            state_std=self.state_std,
            metadata={"method": "HO2 (online, sb3_mo2.HO2Online)"},
        )

    def _build(self, lr_schedule: Schedule) -> None:
        critic_arch = self.net_arch if self.critic_net_arch is None else self.critic_net_arch
        self.options = self._make_options()
        if self.init_std is not None:
            self._set_initial_std(self.init_std)
        self.options_target = self._make_options()
        self.options_target.load_state_dict(self.options.state_dict())
        self.critic = OptionCritic(self.state_dim, self.action_dim, self.num_options, critic_arch)
        self.critic_target = OptionCritic(self.state_dim, self.action_dim, self.num_options, critic_arch)
        self.critic_target.load_state_dict(self.critic.state_dict())
        for module in (self.options_target, self.critic_target):
            module.requires_grad_(False)
            module.train(False)
        optimizer_kwargs = fast_optimizer_kwargs(self.optimizer_class, self.optimizer_kwargs)
        # SB3 types optimizer_class as type[Optimizer], whose own __init__ takes no lr; its subclasses do
        optimizer_class = cast(Callable[..., th.optim.Optimizer], self.optimizer_class)
        self.optimizer = optimizer_class(self.options.parameters(), lr=lr_schedule(1), **optimizer_kwargs)
        self.critic_optimizer = optimizer_class(self.critic.parameters(), lr=lr_schedule(1), **optimizer_kwargs)
        bounds = (th.as_tensor(self.action_space.low), th.as_tensor(self.action_space.high))  # type: ignore[attr-defined]
        self.register_buffer("action_low", bounds[0].float(), persistent=False)
        self.register_buffer("action_high", bounds[1].float(), persistent=False)

    def _set_initial_std(self, fraction: float) -> None:
        """Start pi^L's std at ``fraction`` of the half-width: the std head's bias, its weights scaled down 10x."""
        low = self.options.low_level
        assert isinstance(low, LowLevelNetwork)  # _make_options: a Box action space's Gaussian pi^L
        half_width = (self.action_space.high - self.action_space.low) / 2  # type: ignore[attr-defined]
        std = np.clip(fraction * half_width, 1.01 * self.std_min, 0.99 * self.std_max)
        share = (np.log(std) - low.log_std_min) / (low.log_std_max - low.log_std_min)  # sigmoid of the head's output
        with th.no_grad():
            head_w, head_b = low.out.weight[..., self.action_dim :], low.out.bias[..., self.action_dim :]
            head_w.mul_(0.1)
            head_b.copy_(th.as_tensor(np.log(share / (1 - share)), dtype=head_b.dtype).expand_as(head_b))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            num_options=self.num_options,
            net_arch=self.net_arch,
            critic_net_arch=self.critic_net_arch,
            controller_component_size=self.controller_component_size,
            std_min=self.std_min,
            std_max=self.std_max,
            init_std=self.init_std,
            state_mean=self.state_mean,
            state_std=self.state_std,
            optimizer_class=self.optimizer_class,
            optimizer_kwargs=self.optimizer_kwargs,
            lr_schedule=self._dummy_schedule,
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        """Train / eval mode of the online networks (the targets stay in eval mode)."""
        self.options.train(mode)
        self.critic.train(mode)
        self.training = mode

    # ------------------------------------------------------------------ network heads

    @staticmethod
    def heads(options: OptionPolicy, states: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """pi^C logits, beta logits ``[..., M]`` and pi^L mean, log-std ``[..., M, A]`` of ``options`` at ``states``.

        The paper's networks (the ones HO2Policy builds: pi^L with one torso per option and a learned std) are
        evaluated by :func:`paper_option_heads`, the same function as the modules' forward in layouts that suit the
        CPU's matmul kernels; other option networks through their modules.
        """
        if _is_paper_structure(options):
            return paper_option_heads(options, states)
        low = options.low_level
        x = options.normalizer(states)
        mean, log_std = low(states if low.sees_raw_states else x)
        return options.controller(x), options.termination(x), mean, log_std

    # ------------------------------------------------------------------ the update's network passes

    def compile_networks(self) -> None:
        """Compile the update's network passes with ``torch.compile`` (each compiles at its first call): the batched
        option networks (:func:`paper_option_heads`, online and target), the critic's forward and the target critic's
        pass over sampled actions. Acting and :meth:`heads` stay eager; parameters and ``state_dict`` are untouched."""
        self._compiled = {
            "heads": th.compile(paper_option_heads, dynamic=False),
            "critic": th.compile(self.critic.forward, dynamic=False),
            "target_values": th.compile(self.critic_target.option_values, dynamic=False),
        }

    def uncompile_networks(self) -> None:
        """Run the update's network passes eagerly again."""
        self._compiled = None

    def update_heads(self, options: OptionPolicy, states: th.Tensor) -> tuple[th.Tensor, th.Tensor, th.Tensor, th.Tensor]:
        """:meth:`heads` for the update (compiled after :meth:`compile_networks`)."""
        if self._compiled is None or not _is_paper_structure(options):
            return self.heads(options, states)
        return self._compiled["heads"](options, states)

    def update_q_values(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The online critic's ``Q(s, a, .)`` for the update (compiled after :meth:`compile_networks`)."""
        return self.critic(states, actions) if self._compiled is None else self._compiled["critic"](states, actions)

    def update_target_values(self, states: th.Tensor, actions: th.Tensor) -> th.Tensor:
        """The target critic's ``Q'(s, a_{o,k}, o)`` for the update (compiled after :meth:`compile_networks`)."""
        if self._compiled is None:
            return self.critic_target.option_values(states, actions)
        return self._compiled["target_values"](states, actions)

    def clip_actions(self, actions: th.Tensor) -> th.Tensor:
        """Actions clipped to the action space's bounds (what the env executes)."""
        return th.maximum(th.minimum(actions, self.action_high), self.action_low)

    # ------------------------------------------------------------------ acting

    @th.no_grad()
    def act(
        self, states: th.Tensor, current_options: np.ndarray, deterministic: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One call-and-return step for a batch of envs (see the module docstring).

        :param states: ``[n, D]``
        :param current_options: int ``[n]``, the option executing before this step, or ``NO_OPTION`` (-1) at an
            episode's first step
        :param deterministic: terminate when beta >= 0.5, pick pi^C's most probable option and act with pi^L's mean
        :return: the actions ``[n, A]`` (not clipped), the options executing now ``[n]`` and whether a new option was
            chosen at this step ``[n]`` (True at episode starts)
        """
        controller_logits, termination_logits, mean, log_std = self.heads(self.options, states)
        current = th.as_tensor(np.asarray(current_options, dtype=np.int64), device=states.device)
        starts = current < 0
        beta = th.sigmoid(termination_logits.gather(-1, current.clamp(min=0).unsqueeze(-1)).squeeze(-1))
        if deterministic:
            terminate = starts | (beta >= 0.5)
            chosen = controller_logits.argmax(-1)
        else:
            terminate = starts | (th.rand_like(beta) < beta)
            chosen = th.multinomial(th.softmax(controller_logits, dim=-1), 1).squeeze(-1)
        options = th.where(terminate, chosen, current)
        index = options.view(-1, 1, 1).expand(-1, 1, self.action_dim)
        action_mean = mean.gather(1, index).squeeze(1)
        if deterministic:
            actions = action_mean
        else:
            actions = action_mean + log_std.gather(1, index).squeeze(1).exp() * th.randn_like(action_mean)
        return actions.cpu().numpy(), options.cpu().numpy(), terminate.cpu().numpy()

    def act_numpy(
        self, states: np.ndarray, current_options: np.ndarray, deterministic: bool = False
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`act` in numpy, for the acting loops (a fraction of torch's per-call cost at one state per env): the
        options' numpy forward (:meth:`OptionPolicy.call_and_return_numpy
        <sb3_mo2.options.numpy_forward.NumpyForward.call_and_return_numpy>`).

        The weights are float32 numpy copies, rebuilt whenever a parameter changes (an optimiser step, fused ones
        included, :meth:`mark_weights_changed`, or a bumped version counter, as ``load_state_dict`` does); the draws
        come from numpy's global generator, which SB3's ``set_random_seed`` seeds.

        :param states: ``[n, D]``
        :param current_options: int ``[n]``, the executing options (``NO_OPTION`` at an episode's first step)
        :param deterministic: as :meth:`act`
        :return: as :meth:`act`: actions ``[n, A]`` (not clipped), options ``[n]``, new-execution flags ``[n]``
        """
        return self.options.call_and_return_numpy(states, current_options, deterministic)

    def mark_weights_changed(self) -> None:
        """Rebuild :meth:`act_numpy`'s weight copies (the options' numpy weights) at its next call; optimiser steps over
        the options' parameters, fused ones included, do it themselves (:mod:`sb3_mo2.options.numpy_forward`)."""
        self.options.mark_weights_changed()

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        """Actions of fresh executions (an option chosen by pi^C at every state), as :meth:`_predict`."""
        return self._predict(obs, deterministic)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        # Without the executing option (SB3's policy.predict has no state), every state starts an execution.
        assert isinstance(observation, th.Tensor)
        starts = np.full(observation.shape[0], NO_OPTION, dtype=np.int64)
        actions, _, _ = self.act(observation, starts, deterministic)
        return self.clip_actions(th.as_tensor(actions, device=observation.device))
