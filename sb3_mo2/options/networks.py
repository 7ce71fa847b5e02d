"""The option networks pi^C, pi^L and beta (paper appendix A), each evaluated for all options in one batched pass.

Architecture (appendix A, Table 4: every module is a feed-forward torso with hidden layers (256, 256), ELU
activations and a linear output; tanh / softmax are applied where an output range is needed):

- pi^C (:class:`ControllerNetwork`): shared torso, then "a component layer of size 128 for each option": per option
  a 128-unit ELU layer on the torso features followed by a linear unit giving that option's logit. The M component
  layers are one ``[H, M * 128]`` matmul plus a per-option dot product; a softmax over the M logits gives pi^C.
- pi^L (:class:`LowLevelNetwork`): one independent torso per option (the options share no weights), each giving a
  diagonal Gaussian over actions: mean = tanh(.) scaled to ``mean_range`` times the action bounds' half-width around
  their centre, std from a log-std head squashed smoothly into ``[log std_min, log std_max]``. The M torsos run as
  batched matrix products (weights ``[M, in, out]``), not as a Python loop. Beyond the paper, pi^L may share one
  torso across the options, see only some state dimensions, and have a state-independent or fixed std
  (:class:`LowLevelNetwork`).

  Two likelihoods (:data:`LIKELIHOODS`) score a dataset action under that Gaussian:

  - ``"gaussian"``: the density of the Gaussian itself (the paper's model; mean range 1).
  - ``"censored"``: the law of ``clip(a, low, high)`` with ``a`` Gaussian, which is how the data was made when the
    behaviour policy's actions were clipped to the bounds (D4RL's PD controller plus noise: 82% of Maze2D steps have a
    dimension exactly at +-1). Per dimension an action strictly inside the bounds scores the Gaussian density, an
    action at a bound scores the Gaussian's tail mass beyond it, ``log Phi((mu - high) / sigma)`` or
    ``log Phi((low - mu) / sigma)`` (a Tobit likelihood). Under the plain Gaussian those clipped steps drive the std
    onto its floor (every clipped step then scores ~+2.5 nats) and spend the option switches on modelling clipping
    noise; the censored model puts the mass where the data has it, and a mean range above 1 lets a policy that
    commands beyond the bound (the PD law does) say so. Acting is the same for both: ``clip(mean + std * noise)``.
- pi^L over Discrete actions (:class:`CategoricalLowLevelNetwork`): the same torsos (one per option, or one shared
  with a head per option), each giving the logits of a categorical distribution over the n actions; the likelihood of
  a dataset action is its log-softmax probability. Beyond the paper, whose domains have continuous actions (it states
  that MO2 supports discrete ones too).
- beta (:class:`TerminationNetwork`): one torso with M outputs, the termination logits of the M options.

All networks map states ``[..., D]`` to ``[..., M]`` (pi^L: mean and std ``[..., M, A]``). An optional input
normalisation ``(s - mean) / std`` uses dataset statistics stored as buffers (so they are saved with the weights).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from sb3_mo2.common.input_transforms import frame_transform

__all__ = [
    "ACTION_TYPES",
    "HEADING_MODES",
    "LIKELIHOODS",
    "LOW_LEVEL_STD_MODES",
    "LOW_LEVEL_TORSOS",
    "CategoricalLowLevelNetwork",
    "ControllerNetwork",
    "LowLevelNetwork",
    "StateNormalizer",
    "TerminationNetwork",
    "censored_gaussian_log_prob",
    "check_input_dims",
    "diag_gaussian_log_prob",
    "mlp",
]

#: the action spaces pi^L models: Box (a diagonal Gaussian per option) or Discrete (a categorical per option)
ACTION_TYPES = ("box", "discrete")
#: pi^L's likelihood models (see the module docstring)
LIKELIHOODS = ("gaussian", "censored")
#: default ``mean_range`` per likelihood: the censored model's mean may lie beyond the bounds (measured best at 5,
#: benchmarks/RESULTS_HISTORY.md, 2026-12-17, "Options that travel")
DEFAULT_MEAN_RANGE = {"gaussian": 1.0, "censored": 5.0}
#: pi^L torsos: one per option (the paper's), one shared by all options with a head per option, or one shared network
#: fed the state in the body's own frame and each option's compass heading in that frame: the frame transform of that
#: name (:mod:`sb3_mo2.common.input_transforms`; ``heading_frame``: the ant's, registered by :mod:`sb3_mo2.ant`)
LOW_LEVEL_TORSOS = ("separate", "shared", "heading_frame")
#: the heading of each option of the ``heading_frame`` torso: given (``2 pi k / M``) or a learnt parameter
HEADING_MODES = ("fixed", "learned")
#: pi^L standard deviations: a state-dependent head (the paper's), a learnt constant per option, or a fixed value
LOW_LEVEL_STD_MODES = ("learned", "state_independent", "fixed")
#: ``std_mode="fixed"``'s default standard deviation (the ant collector's action noise is 0.1)
DEFAULT_FIXED_STD = 0.1


def mlp(input_dim: int, net_arch: Sequence[int], output_dim: int | None = None) -> nn.Sequential:
    """A feed-forward torso: Linear + ELU per hidden layer, optionally a final linear output layer."""
    layers: list[nn.Module] = []
    last = input_dim
    for width in net_arch:
        layers += [nn.Linear(last, width), nn.ELU()]
        last = width
    if output_dim is not None:
        layers.append(nn.Linear(last, output_dim))
    return nn.Sequential(*layers)


class StateNormalizer(nn.Module):
    """``(s - mean) / std`` with the statistics stored as buffers; the identity when no statistics are given.

    :param state_dim: D
    :param mean: per-dimension mean (e.g. of the training split); ``None`` for no normalisation
    :param std: per-dimension standard deviation; values below ``1e-6`` are replaced by 1
    """

    # buffers, declared for type checkers (nn.Module holds them)
    mean: torch.Tensor
    std: torch.Tensor

    def __init__(self, state_dim: int, mean: torch.Tensor | None = None, std: torch.Tensor | None = None) -> None:
        super().__init__()
        self.enabled = mean is not None or std is not None
        mean_t = torch.zeros(state_dim) if mean is None else torch.as_tensor(mean, dtype=torch.float32).reshape(state_dim)
        std_t = torch.ones(state_dim) if std is None else torch.as_tensor(std, dtype=torch.float32).reshape(state_dim)
        std_t = torch.where(std_t < 1e-6, torch.ones_like(std_t), std_t)
        self.register_buffer("mean", mean_t.clone())
        self.register_buffer("std", std_t.clone())

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        if not self.enabled:
            return states
        return (states - self.mean) / self.std


class ControllerNetwork(nn.Module):
    """pi^C(o | s): torso, then a 128-unit ELU component layer per option and one logit per option.

    :param state_dim: D
    :param num_options: M
    :param net_arch: hidden layers of the shared torso
    :param component_size: width of each option's component layer (128 in the paper)
    """

    def __init__(self, state_dim: int, num_options: int, net_arch: Sequence[int], component_size: int = 128) -> None:
        super().__init__()
        self.num_options = num_options
        self.component_size = component_size
        self.torso = mlp(state_dim, net_arch)
        last = net_arch[-1] if len(net_arch) else state_dim
        self.components = nn.Linear(last, num_options * component_size)
        self.head_weight = nn.Parameter(torch.empty(num_options, component_size))
        self.head_bias = nn.Parameter(torch.zeros(num_options))
        nn.init.uniform_(self.head_weight, -1 / math.sqrt(component_size), 1 / math.sqrt(component_size))

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """:return: logits ``[..., M]``"""
        h = F.elu(self.components(self.torso(states)))
        h = h.unflatten(-1, (self.num_options, self.component_size))
        return (h * self.head_weight).sum(-1) + self.head_bias


class _BatchedLinear(nn.Module):
    """M independent linear layers applied to M inputs ``[M, N, in] -> [M, N, out]`` (one bmm)."""

    def __init__(self, num_options: int, in_features: int, out_features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(num_options, in_features, out_features))
        self.bias = nn.Parameter(torch.empty(num_options, 1, out_features))
        bound = 1 / math.sqrt(in_features)  # nn.Linear's default init, per option
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class LowLevelNetwork(nn.Module):
    """pi^L(a | s, o) for all M options at once, each option a diagonal Gaussian over actions.

    The paper's pi^L (the defaults) has one independent torso per option and a state-dependent std. Three settings
    change what pi^L is, each saved with the weights (:meth:`config`):

    - ``torso="shared"``: one torso for all options and a linear head per option. Every dataset step then trains the
      features of the gait, and the step is cheaper (one torso on ``N`` rows instead of ``M``; ``bench_offline.py``);
      the options differ only in their heads.
    - ``torso="heading_frame"`` (ant states only): one network for all options that sees the ant's proprioception
      with the yaw removed and option k's compass direction ``2 pi k / M`` in the ant's own frame, i.e. the
      observation of the project's ant walker (:func:`sb3_mo2.ant.frames.heading_frame_observation`) with option
      k's heading as its command (the frame transform registered under the torso's name,
      :mod:`sb3_mo2.common.input_transforms`). A planar walker's dynamics do not depend on its yaw, so every
      dataset step trains the one gait, and option k walks towards heading k by construction: the options are learnt
      walkers whose heading the posterior, pi^C and beta still have to infer from the data. It never sees x, y. Its
      inputs are normalised with statistics of the data's yaw-free proprioception (:meth:`set_frame_statistics`).
    - ``input_dims``: the state dimensions pi^L sees (pi^C, beta and p~T keep the full state). Hiding where the agent
      is (x, y) from pi^L leaves the option index as the only way to say where to go (information asymmetry, Salter
      et al., "Priors, hierarchy, and information asymmetry for skill transfer in reinforcement learning", 2022).
    - ``std_mode``: ``"learned"`` (the paper's: a state-dependent log-std head squashed into
      ``[log std_min, log std_max]``; ``std_min`` is its floor), ``"state_independent"`` (a learnt log-std per option
      and action dimension, squashed the same way, as SB3's Gaussian policies) or ``"fixed"`` (``fixed_std`` for
      every dimension: the likelihood is then a scaled squared error, which fits the mean of hard targets instead of
      widening the std on them).

    :param state_dim: D
    :param action_dim: A
    :param num_options: M
    :param net_arch: hidden layers of each option's torso (of the shared torso with ``torso="shared"``)
    :param action_low: lower action bounds (the tanh mean is scaled into ``[low, high]``, widened by ``mean_range``)
    :param action_high: upper action bounds
    :param std_min: floor of the standard deviation
    :param std_max: ceiling of the standard deviation
    :param likelihood: ``"gaussian"`` or ``"censored"`` (see the module docstring)
    :param mean_range: the mean lies in ``centre +- mean_range * half-width`` of the bounds (default: 1 for
        ``"gaussian"``, 5 for ``"censored"``)
    :param torso: ``"separate"`` (paper) or ``"shared"``
    :param input_dims: the state dimensions pi^L sees (``None``: all)
    :param std_mode: ``"learned"`` (paper), ``"state_independent"`` or ``"fixed"``
    :param fixed_std: the standard deviation of ``std_mode="fixed"``
    :param headings: ``torso="heading_frame"``: ``"fixed"`` (option k walks the given compass heading ``2 pi k / M``)
        or ``"learned"`` (each option's heading is a parameter, initialised at a uniformly random angle, and trained
        with the rest: the direction is not given)
    """

    # buffers and parameters, declared for type checkers (nn.Module holds them)
    action_scale: torch.Tensor
    action_bias: torch.Tensor
    action_low: torch.Tensor
    action_high: torch.Tensor
    input_index: torch.Tensor
    log_std_param: torch.Tensor
    option_angles: torch.Tensor
    frame_mean: torch.Tensor
    frame_std: torch.Tensor

    def __init__(
        self,
        state_dim: int,
        action_dim: int,
        num_options: int,
        net_arch: Sequence[int],
        action_low: Sequence[float] | torch.Tensor | np.ndarray,
        action_high: Sequence[float] | torch.Tensor | np.ndarray,
        std_min: float = 0.01,
        std_max: float = 2.0,
        likelihood: str = "gaussian",
        mean_range: float | None = None,
        torso: str = "separate",
        input_dims: Sequence[int] | None = None,
        std_mode: str = "learned",
        fixed_std: float = DEFAULT_FIXED_STD,
        headings: str = "fixed",
    ) -> None:
        super().__init__()
        if headings not in HEADING_MODES:
            raise ValueError(f"low-level headings must be one of {HEADING_MODES}, got {headings!r}")
        if headings != "fixed" and torso != "heading_frame":
            raise ValueError("learned low-level headings belong to the 'heading_frame' torso")
        if not 0 < std_min < std_max:
            raise ValueError(f"need 0 < std_min < std_max, got std_min={std_min}, std_max={std_max}")
        if likelihood not in LIKELIHOODS:
            raise ValueError(f"likelihood must be one of {LIKELIHOODS}, got {likelihood!r}")
        if torso not in LOW_LEVEL_TORSOS:
            raise ValueError(f"low-level torso must be one of {LOW_LEVEL_TORSOS}, got {torso!r}")
        if std_mode not in LOW_LEVEL_STD_MODES:
            raise ValueError(f"low-level std mode must be one of {LOW_LEVEL_STD_MODES}, got {std_mode!r}")
        fixed_std = float(fixed_std)
        if not (math.isfinite(fixed_std) and fixed_std > 0):
            raise ValueError(f"fixed_std must be a positive number, got {fixed_std!r}")
        self.input_dims = check_input_dims(input_dims, state_dim)
        if torso == "heading_frame":
            frame = frame_transform(torso)
            if state_dim != frame.state_dim:
                raise ValueError(f"low-level torso {torso!r} needs {frame.describe}, got {state_dim}-dim states")
            if self.input_dims is not None:
                raise ValueError("low-level torso 'heading_frame' chooses its own inputs: leave low-level inputs unset")
        mean_range = DEFAULT_MEAN_RANGE[likelihood] if mean_range is None else float(mean_range)
        if not (math.isfinite(mean_range) and mean_range > 0):
            raise ValueError(f"mean_range must be a positive number, got {mean_range!r}")
        self.likelihood = likelihood
        self.mean_range = mean_range
        self.torso = torso
        self.std_mode = std_mode
        self.fixed_std = fixed_std
        self.num_options = num_options
        self.action_dim = action_dim
        low = torch.as_tensor(action_low, dtype=torch.float32).reshape(action_dim)
        high = torch.as_tensor(action_high, dtype=torch.float32).reshape(action_dim)
        if not torch.isfinite(low).all() or not torch.isfinite(high).all() or (high <= low).any():
            raise ValueError(f"action bounds must be finite with high > low, got low={low.tolist()}, high={high.tolist()}")
        self.register_buffer("action_scale", (high - low) / 2)
        self.register_buffer("action_bias", (high + low) / 2)
        self.register_buffer("action_low", low.clone(), persistent=False)
        self.register_buffer("action_high", high.clone(), persistent=False)
        if self.input_dims is not None:
            self.register_buffer("input_index", torch.tensor(self.input_dims, dtype=torch.long), persistent=False)
        self.log_std_min = math.log(std_min)
        self.log_std_max = math.log(std_max)
        widths = list(net_arch)
        if not widths:
            raise ValueError("the low-level policy needs at least one hidden layer")
        in_dim = state_dim if self.input_dims is None else len(self.input_dims)
        self.input_dim = in_dim  # heading_frame: the frame features and the 2-dim direction (the ant's: 27 + 2 = 29 too)
        self._head_dim = 2 * action_dim if std_mode == "learned" else action_dim
        if torso == "separate":
            # first layer: one [D, M * H] matmul shared by the M options' inputs (they all see the same state)
            self.first = nn.Linear(in_dim, num_options * widths[0])
            nn.init.uniform_(self.first.weight, -1 / math.sqrt(in_dim), 1 / math.sqrt(in_dim))
            self.hidden = nn.ModuleList(_BatchedLinear(num_options, a, b) for a, b in itertools.pairwise(widths))
            self.out = _BatchedLinear(num_options, widths[-1], self._head_dim)
            self._first_width = widths[0]
        elif torso == "shared":
            self.trunk = mlp(in_dim, widths)
            self.heads = nn.Linear(widths[-1], num_options * self._head_dim)
        else:
            self.trunk = mlp(in_dim, widths)
            self.heads = nn.Linear(widths[-1], self._head_dim)  # one head: the option enters as the direction input
            self.register_buffer("frame_mean", torch.zeros(frame.feature_dim))
            self.register_buffer("frame_std", torch.ones(frame.feature_dim))
            if headings == "learned":
                self.option_angles = nn.Parameter(2 * math.pi * torch.rand(num_options))
            else:
                angles = 2 * math.pi * torch.arange(num_options, dtype=torch.float32) / num_options
                self.register_buffer("option_angles", angles, persistent=False)
        self.headings = headings
        if std_mode == "state_independent":
            # pre-sigmoid value 0: the std starts at the geometric-ish middle of [std_min, std_max], like the learned head
            self.log_std_param = nn.Parameter(torch.zeros(num_options, action_dim))

    def config(self) -> dict[str, Any]:
        """The settings beyond the paper's pi^L, as plain values (empty for the paper's network)."""
        config: dict[str, Any] = {}
        if self.torso != "separate":
            config["low_level_torso"] = self.torso
        if self.input_dims is not None:
            config["low_level_inputs"] = list(self.input_dims)
        if self.std_mode != "learned":
            config["low_level_std"] = self.std_mode
            if self.std_mode == "fixed":
                config["low_level_fixed_std"] = self.fixed_std
        if self.headings != "fixed":
            config["low_level_headings"] = self.headings
        return config

    @property
    def sees_raw_states(self) -> bool:
        """Whether :meth:`forward` takes unnormalised states (``torso="heading_frame"`` normalises its own inputs)."""
        return self.torso == "heading_frame"

    def set_frame_statistics(self, states: torch.Tensor) -> None:
        """``torso="heading_frame"``: normalise the frame features (the ant's yaw-free proprioception) with the mean /
        std of these raw states'.

        :param states: ``[N, D]`` unnormalised states (e.g. a sample of the training split)
        """
        if self.torso != "heading_frame":
            raise ValueError(f"frame statistics belong to the 'heading_frame' torso, this one is {self.torso!r}")
        frame = frame_transform(self.torso)
        with torch.no_grad():
            canon, _ = frame.torch_features(torch.as_tensor(states, dtype=torch.float64).reshape(-1, frame.state_dim))
            std = canon.std(dim=0)
            self.frame_mean.copy_(canon.mean(dim=0).to(self.frame_mean))
            self.frame_std.copy_(torch.where(std < 1e-6, torch.ones_like(std), std).to(self.frame_std))

    def _heading_frame_forward(self, states: torch.Tensor) -> torch.Tensor:
        frame = frame_transform(self.torso)
        canon, yaw = frame.torch_features(states)
        canon = (canon - self.frame_mean) / self.frame_std
        relative = self.option_angles - yaw.unsqueeze(-1)  # [N, M]: each option's heading in the ant's frame
        directions = torch.stack([torch.cos(relative), torch.sin(relative)], dim=-1)  # [N, M, 2]
        first, *rest = self.trunk
        assert isinstance(first, nn.Linear)
        proprio_dims = frame.feature_dim
        # the first layer's proprioception part once per state, its direction part per option
        h = F.linear(canon, first.weight[:, :proprio_dims], first.bias).unsqueeze(1)
        h = h + F.linear(directions, first.weight[:, proprio_dims:])
        for module in rest:
            h = module(h)
        return self.heads(h)  # [N, M, head]

    def select_inputs(self, states: torch.Tensor) -> torch.Tensor:
        """The part of (normalised) states ``[..., D]`` that pi^L sees."""
        return states if self.input_dims is None else states.index_select(-1, self.input_index)

    def forward(self, states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """:return: mean and log-std, each ``[..., M, A]`` (``torso="heading_frame"``: ``states`` unnormalised)"""
        lead = states.shape[:-1]
        x = self.select_inputs(states).reshape(-1, self.input_dim)
        if self.torso == "heading_frame":
            out = self._heading_frame_forward(x)
        elif self.torso == "separate":
            h = F.elu(self.first(x)).reshape(x.shape[0], self.num_options, self._first_width).transpose(0, 1)  # [M, N, H]
            for layer in self.hidden:
                h = F.elu(layer(h))
            out = self.out(h).transpose(0, 1)  # [N, M, head]
        else:
            out = self.heads(self.trunk(x)).unflatten(-1, (self.num_options, self._head_dim))  # [N, M, head]
        a_dim = self.action_dim
        mean = torch.tanh(out[..., :a_dim]) * (self.mean_range * self.action_scale) + self.action_bias
        if self.std_mode == "learned":
            log_std = self.log_std_min + (self.log_std_max - self.log_std_min) * torch.sigmoid(out[..., a_dim:])
        elif self.std_mode == "state_independent":
            log_std = self.log_std_min + (self.log_std_max - self.log_std_min) * torch.sigmoid(self.log_std_param)
            log_std = log_std.expand_as(mean)
        else:
            log_std = mean.new_full((), math.log(self.fixed_std)).expand_as(mean)
        shape = (*lead, self.num_options, self.action_dim)
        return mean.reshape(shape), log_std.reshape(shape)

    def log_prob(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``log pi^L(a | s, o)`` for every option: states ``[..., D]``, actions ``[..., A]`` -> ``[..., M]``."""
        mean, log_std = self(states)
        return self.log_prob_from_params(actions.unsqueeze(-2), mean, log_std)

    def log_prob_from_params(self, actions: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
        """The likelihood of ``actions`` (broadcast against ``mean``) under this network's model, summed over A."""
        if self.likelihood == "censored":
            return censored_gaussian_log_prob(actions, mean, log_std, self.action_low, self.action_high)
        return diag_gaussian_log_prob(actions, mean, log_std)


def check_input_dims(input_dims: Sequence[int] | None, state_dim: int) -> list[int] | None:
    """Validate pi^L's ``input_dims`` against a D-dim state: distinct integers in ``[0, D)``, at least one.

    :return: the dims as a sorted list, or ``None`` for all dims
    """
    if input_dims is None:
        return None
    if isinstance(input_dims, (str, bytes)) or not hasattr(input_dims, "__iter__"):
        raise ValueError(f"low-level inputs must be a list of state dimensions, got {input_dims!r}")
    dims = []
    for d in input_dims:
        if isinstance(d, bool) or int(d) != d:
            raise ValueError(f"low-level inputs must be integer state dimensions, got {list(input_dims)!r}")
        dims.append(int(d))
    if not dims:
        raise ValueError("low-level inputs must name at least one state dimension")
    if len(set(dims)) != len(dims):
        raise ValueError(f"low-level inputs name a dimension twice: {dims}")
    outside = [d for d in dims if not 0 <= d < state_dim]
    if outside:
        raise ValueError(f"low-level inputs {outside} are outside the {state_dim}-dim state (dims 0..{state_dim - 1})")
    return sorted(dims)


def diag_gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log density of a diagonal Gaussian, summed over the last dim (cheaper than building a Distribution)."""
    z = (x - mean) * torch.exp(-log_std)
    return -0.5 * (z * z).sum(-1) - log_std.sum(-1) - 0.5 * x.shape[-1] * math.log(2 * math.pi)


def censored_gaussian_log_prob(
    x: torch.Tensor,
    mean: torch.Tensor,
    log_std: torch.Tensor,
    low: torch.Tensor,
    high: torch.Tensor,
    tolerance: float = 1e-6,
) -> torch.Tensor:
    """Log-likelihood of ``x = clip(a, low, high)`` with ``a ~ N(mean, diag(exp(log_std)^2))``, summed over the last dim.

    The law is a mixed measure per dimension: point masses ``Phi((low - mu) / sigma)`` at ``low`` and
    ``Phi((mu - high) / sigma)`` at ``high``, the Gaussian density in between; the likelihood takes the mass at a bound
    and the density inside (the Tobit likelihood). Tail masses use ``log_ndtr``, accurate far into the tails.

    :param x: actions, broadcastable against ``mean``
    :param mean: Gaussian means ``[..., A]``
    :param log_std: log standard deviations ``[..., A]``
    :param low: lower bounds ``[A]``
    :param high: upper bounds ``[A]``
    :param tolerance: an action within ``tolerance * (high - low)`` of a bound counts as clipped there
    """
    std_inv = torch.exp(-log_std)
    z = (x - mean) * std_inv
    inside = -0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi)
    margin = tolerance * (high - low)
    at_high = x >= high - margin
    at_low = x <= low + margin
    upper = torch.special.log_ndtr((mean - high) * std_inv)
    lower = torch.special.log_ndtr((low - mean) * std_inv)
    per_dim = torch.where(at_high, upper, torch.where(at_low, lower, inside))
    return per_dim.sum(-1)


class CategoricalLowLevelNetwork(nn.Module):
    """pi^L(a | s, o) over Discrete actions for all M options at once: a categorical per option.

    The torsos are :class:`LowLevelNetwork`'s (``torso="separate"``: one per option, batched; ``"shared"``: one for
    all options with a head per option) and ``input_dims`` selects the state dims pi^L sees; the heads give the
    logits of the n actions. Actions enter one-hot (``[..., n]``), as the dataset stores Discrete actions.

    :param state_dim: D
    :param num_actions: n, the number of actions
    :param num_options: M
    :param net_arch: hidden layers of each option's torso (of the shared torso with ``torso="shared"``)
    :param torso: ``"separate"`` (the paper's layout) or ``"shared"``
    :param input_dims: the state dimensions pi^L sees (``None``: all)
    """

    likelihood = "categorical"
    sees_raw_states = False
    input_index: torch.Tensor  # a buffer, declared for type checkers

    def __init__(
        self,
        state_dim: int,
        num_actions: int,
        num_options: int,
        net_arch: Sequence[int],
        torso: str = "separate",
        input_dims: Sequence[int] | None = None,
    ) -> None:
        super().__init__()
        if torso not in ("separate", "shared"):
            raise ValueError(f"a categorical pi^L's torso must be 'separate' or 'shared', got {torso!r}")
        if num_actions < 2:
            raise ValueError(f"a categorical pi^L needs at least 2 actions, got {num_actions}")
        widths = list(net_arch)
        if not widths:
            raise ValueError("the low-level policy needs at least one hidden layer")
        self.input_dims = check_input_dims(input_dims, state_dim)
        if self.input_dims is not None:
            self.register_buffer("input_index", torch.tensor(self.input_dims, dtype=torch.long), persistent=False)
        self.torso = torso
        self.num_options = num_options
        self.action_dim = num_actions
        self.std_mode = "none"
        in_dim = state_dim if self.input_dims is None else len(self.input_dims)
        self.input_dim = in_dim
        self._head_dim = num_actions
        if torso == "separate":
            self.first = nn.Linear(in_dim, num_options * widths[0])
            nn.init.uniform_(self.first.weight, -1 / math.sqrt(in_dim), 1 / math.sqrt(in_dim))
            self.hidden = nn.ModuleList(_BatchedLinear(num_options, a, b) for a, b in itertools.pairwise(widths))
            self.out = _BatchedLinear(num_options, widths[-1], num_actions)
            self._first_width = widths[0]
        else:
            self.trunk = mlp(in_dim, widths)
            self.heads = nn.Linear(widths[-1], num_options * num_actions)

    def config(self) -> dict[str, Any]:
        """The settings beyond the paper's torso layout, as plain values."""
        config: dict[str, Any] = {}
        if self.torso != "separate":
            config["low_level_torso"] = self.torso
        if self.input_dims is not None:
            config["low_level_inputs"] = list(self.input_dims)
        return config

    def select_inputs(self, states: torch.Tensor) -> torch.Tensor:
        """The part of (normalised) states ``[..., D]`` that pi^L sees."""
        return states if self.input_dims is None else states.index_select(-1, self.input_index)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """:return: the log-probabilities of the actions (normalised logits), ``[..., M, n]``"""
        lead = states.shape[:-1]
        x = self.select_inputs(states).reshape(-1, self.input_dim)
        if self.torso == "separate":
            h = F.elu(self.first(x)).reshape(x.shape[0], self.num_options, self._first_width).transpose(0, 1)
            for layer in self.hidden:
                h = F.elu(layer(h))
            out = self.out(h).transpose(0, 1)  # [N, M, n]
        else:
            out = self.heads(self.trunk(x)).unflatten(-1, (self.num_options, self.action_dim))
        return torch.log_softmax(out, dim=-1).reshape(*lead, self.num_options, self.action_dim)

    def log_prob(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """``log pi^L(a | s, o)`` for every option: states ``[..., D]``, one-hot actions ``[..., n]`` -> ``[..., M]``."""
        return self.log_prob_from_params(actions.unsqueeze(-2), self(states))

    @staticmethod
    def log_prob_from_params(actions: torch.Tensor, log_probs: torch.Tensor) -> torch.Tensor:
        """The log-probability of one-hot ``actions`` (broadcast against ``log_probs`` ``[..., n]``)."""
        return (log_probs * actions).sum(-1)


class TerminationNetwork(nn.Module):
    """beta(s, o): a torso with M outputs, the termination logits.

    :param state_dim: D
    :param num_options: M
    :param net_arch: hidden layers
    """

    def __init__(self, state_dim: int, num_options: int, net_arch: Sequence[int]) -> None:
        super().__init__()
        self.net = mlp(state_dim, net_arch, num_options)

    def forward(self, states: torch.Tensor) -> torch.Tensor:
        """:return: termination logits ``[..., M]``"""
        return self.net(states)
