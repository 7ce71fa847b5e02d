"""The numpy forward of the option networks, for acting: OptionEnv's options protocol one state at a time, and
call-and-return acting over a batch of envs (``HO2Online``'s acting loops).

:class:`NumpyForward` (mixed into :class:`~sb3_mo2.options.policy.OptionPolicy`) computes ``act``,
``termination_prob``, ``termination_prob_and_act``, ``controller_probs`` (one state) and :meth:`call_and_return_numpy`
(``[n, D]`` states, each with its executing option) from cached float32 numpy copies of the torch weights, so that a
step costs a few small matrix products and no torch call. The copies come in two layouts, each built on first use:
per option a chain of ``[out, in]`` matrices with the input normalisation folded into the first layers (one state:
matrix-vector products), and ``[in, out]`` / ``[M, in, out]`` blocks for a batch of states (its own normalisation).

One cache serves both, and it is dropped whenever the weights may have changed: a parameter's or buffer's version
counter moved (optimiser steps and ``load_state_dict`` bump them), ``.to()`` / ``.double()`` (``OptionPolicy._apply``),
:meth:`~NumpyForward.mark_weights_changed`, or any optimiser step over the module's parameters: fused optimisers
(``torch.optim.Adam(fused=True)``) write the parameters without bumping their version counters, so a global
optimiser step hook (``torch.optim.optimizer.register_optimizer_step_post_hook``, registered when this module is
imported) marks the weights of every module with a live cache whose parameters the stepped optimiser holds.

The torch module it is mixed into provides the networks (``normalizer``, ``controller``, ``low_level``,
``termination``), the sizes (``state_dim``, ``action_dim``, ``num_options``, ``controller_component_size``), the bounds
(``action_low``, ``action_high``), a generator ``_rng`` and the cache slots ``_np_cache``, ``_np_cache_key``,
``_cached_tensors``. The frame torso's inputs come from its registered frame transform
(:mod:`sb3_mo2.common.input_transforms`).
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn
from torch.optim.optimizer import register_optimizer_step_post_hook

from sb3_mo2.common.input_transforms import frame_transform

__all__ = ["NumpyForward"]

#: the modules whose numpy weight copies are live (their parameters' optimiser steps drop them)
_WATCHED: weakref.WeakSet[Any] = weakref.WeakSet()
_WATCHED_LOCK = threading.Lock()


def _after_optimizer_step(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
    """Drop the numpy weights of the watched modules whose parameters ``optimizer`` has just stepped."""
    if not _WATCHED:
        return
    stepped = {id(p) for group in optimizer.param_groups for p in group["params"]}
    with _WATCHED_LOCK:
        modules = list(_WATCHED)
    for module in modules:
        if not stepped.isdisjoint(module._np_param_ids):
            module.mark_weights_changed()


register_optimizer_step_post_hook(_after_optimizer_step)


class NumpyForward:
    """The options protocol's numpy methods of a torch options module (see the module docstring)."""

    state_dim: int
    action_dim: int
    controller_component_size: int
    action_low: np.ndarray
    action_high: np.ndarray
    _rng: np.random.Generator
    _np_cache: dict[str, Any] | None
    _np_cache_key: list[int] | None
    _cached_tensors: list[torch.Tensor] | None
    _np_param_ids: frozenset[int]

    if TYPE_CHECKING:  # what the torch module it is mixed into provides
        normalizer: Any
        controller: Any
        low_level: Any
        termination: Any

        @property
        def num_options(self) -> int: ...

        def parameters(self, recurse: bool = True) -> Iterator[nn.Parameter]: ...

        def buffers(self, recurse: bool = True) -> Iterator[torch.Tensor]: ...

    def act(
        self, state: np.ndarray, option: int, deterministic: bool = False, rng: np.random.Generator | None = None
    ) -> np.ndarray:
        """A primitive action of option ``option`` at ``state`` (a ~ pi^L(. | s, o), clipped to the action bounds; for
        Discrete actions an integer of the action space).

        :param state: option state ``[D]``
        :param option: option index in ``[0, M)``
        :param deterministic: return the Gaussian's mean (Discrete: the most probable action) instead of a sample
        :param rng: generator for the noise (default: the policy's own, see :meth:`seed`)
        """
        option = self._check_option(option)
        cache = self._numpy_weights()
        weight, bias = cache["low"][option][0]
        inputs = self._check_state_np(state)
        if cache["frame"] is not None:
            inputs = self._frame_inputs(inputs, option, cache)
        hidden = _elu_(np.dot(weight, inputs) + bias)
        return self._action_from_hidden(hidden, option, deterministic, rng, cache)

    @staticmethod
    def _frame_inputs(state: np.ndarray, option: int, cache: dict[str, Any]) -> np.ndarray:
        transform, mean, std, directions = cache["frame"]
        features = transform.numpy_observation(state, directions[option])
        features[:-2] = (features[:-2] - mean) / std
        return features

    def termination_prob(self, state: np.ndarray, option: int) -> float:
        """beta(state, option): the probability that ``option`` terminates on reaching ``state``."""
        option = self._check_option(option)
        cache = self._numpy_weights()
        weight, bias = cache["termination"][0]
        hidden = _elu_(np.dot(weight, self._check_state_np(state)) + bias)
        return self._termination_from_hidden(hidden, option, cache)

    def termination_prob_and_act(
        self,
        state: np.ndarray,
        option: int,
        deterministic: bool = False,
        draw: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> tuple[float, np.ndarray | None]:
        """``beta = termination_prob(state, option)`` and, unless the termination fires, ``act(state, option, ...)``.

        The optional one-call method of ``OptionEnv``'s protocol, for the state an option reaches at every step: one
        check of the arguments and of the weight cache instead of two, and beta's and pi^L's first layers as one
        matrix product. The termination fires when ``draw < beta``;
        then no action is computed (and no noise drawn, so the generator's stream is that of the two separate calls).

        :param state: option state ``[D]``
        :param option: option index in ``[0, M)``
        :param deterministic: return the Gaussian's mean instead of a sample
        :param draw: a uniform number in ``[0, 1)`` for the termination draw (``None``: always return an action)
        :param rng: generator for the action noise (default: the policy's own, see :meth:`seed`)
        :return: ``(beta, action)``, with ``action = None`` if the termination fired
        """
        option = self._check_option(option)
        cache = self._numpy_weights()
        if cache["frame"] is not None:  # pi^L's first layer reads other inputs than beta's: two calls
            beta = self.termination_prob(state, option)
            if draw is not None and draw < beta:
                return beta, None
            return beta, self.act(state, option, deterministic, rng)
        weight, bias, split = cache["first_layers"][option]  # beta's and pi^L(., o)'s first layers, stacked
        hidden = _elu_(np.dot(weight, self._check_state_np(state)) + bias)
        beta = self._termination_from_hidden(hidden[:split], option, cache)
        if draw is not None and draw < beta:
            return beta, None
        return beta, self._action_from_hidden(hidden[split:], option, deterministic, rng, cache)

    def _action_from_hidden(
        self, h: np.ndarray, option: int, deterministic: bool, rng: np.random.Generator | None, cache: dict[str, Any]
    ) -> np.ndarray:
        layers = cache["low"][option]
        for weight, bias in layers[1:-1]:
            h = _elu_(np.dot(weight, h) + bias)
        out_w, out_b = layers[-1]
        out = np.dot(out_w, h) + out_b
        if cache["categorical"]:
            return self._categorical_action(out, deterministic, rng)
        a_dim = self.action_dim
        mean = np.tanh(out[:a_dim]) * cache["mean_scale"] + cache["action_bias"]
        if deterministic:
            action = mean
        else:
            constant = cache["constant_log_std"]
            if constant is None:
                log_std = cache["log_std_min"] + cache["log_std_range"] / (1.0 + np.exp(-out[a_dim:]))
            else:
                log_std = constant[option]
            noise = (rng if rng is not None else self._rng).standard_normal(a_dim, dtype=np.float32)
            action = mean + np.exp(log_std) * noise
        return np.minimum(np.maximum(action, self.action_low), self.action_high)

    def _categorical_action(self, logits: np.ndarray, deterministic: bool, rng: np.random.Generator | None) -> Any:
        """An action of the categorical pi^L from its logits: the most probable one, or a draw (inverse CDF)."""
        start: int = getattr(self, "action_start", 0)
        if deterministic:
            return np.int64(int(np.argmax(logits)) + start)
        probs = np.exp(logits - logits.max()).astype(np.float64)
        cumulative = np.cumsum(probs)
        draw = (rng if rng is not None else self._rng).random() * cumulative[-1]
        return np.int64(min(int(np.searchsorted(cumulative, draw, side="right")), logits.shape[0] - 1) + start)

    @staticmethod
    def _termination_from_hidden(h: np.ndarray, option: int, cache: dict[str, Any]) -> float:
        for weight, bias in cache["termination"][1:]:
            h = _elu_(np.dot(weight, h) + bias)
        out_w, out_b = cache["termination_out"]
        logit = float(np.dot(out_w[option], h)) + out_b[option]  # only the row of this option
        if logit >= 0.0:
            return 1.0 / (1.0 + math.exp(-logit))
        odds = math.exp(logit)
        return odds / (1.0 + odds)

    def controller_probs(self, state: np.ndarray) -> np.ndarray:
        """pi^C(. | state) as a probability vector ``[M]``."""
        cache = self._numpy_weights()
        h = self._check_state_np(state)
        for weight, bias in cache["controller_torso"]:
            h = _elu_(np.dot(weight, h) + bias)
        comp_w, comp_b = cache["controller_components"]
        h = _elu_(np.dot(comp_w, h) + comp_b).reshape(self.num_options, self.controller_component_size)
        logits = ((h * cache["controller_head_w"]).sum(-1) + cache["controller_head_b"]).astype(np.float64)
        probs = np.exp(logits - logits.max())
        return probs / probs.sum()

    def sample_option(self, state: np.ndarray, rng: np.random.Generator | None = None) -> int:
        """An option drawn from pi^C(. | state)."""
        cumulative = np.cumsum(self.controller_probs(state))
        draw = (rng if rng is not None else self._rng).random() * cumulative[-1]
        return min(int(np.searchsorted(cumulative, draw, side="right")), self.num_options - 1)

    def call_and_return_numpy(
        self,
        states: np.ndarray,
        current_options: np.ndarray,
        deterministic: bool = False,
        *,
        rng: np.random.Generator | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One call-and-return step for a batch of envs (the model of the paper's eqs. 1-2), in numpy.

        At an episode's first step (``current_options`` ``-1``) ``o ~ pi^C(. | s)``; later the executing option
        terminates with probability ``beta(s, o)`` and, if it does, ``o ~ pi^C(. | s)`` (it may pick the same option
        again); then ``a ~ pi^L(. | s, o)``, not clipped. With ``deterministic=True`` the option terminates when
        ``beta >= 0.5``, the new one is pi^C's most probable and the action is pi^L's mean. For the paper's pi^L (one
        torso per option, a learned std, all state dims), as ``HO2Online`` builds it.

        :param states: ``[n, D]``
        :param current_options: int ``[n]``, the option executing before this step, or ``-1`` at an episode's first step
        :param deterministic: terminate when beta >= 0.5, pick pi^C's most probable option and act with pi^L's mean
        :param rng: generator of the draws (default: numpy's global one, which SB3's ``set_random_seed`` seeds)
        :return: the actions ``[n, A]`` (float32, not clipped), the options executing now ``[n]`` and whether a new
            option was chosen at this step ``[n]`` (True at episode starts)
        :raises ValueError: options with another pi^L
        """
        weights = self._numpy_layout("batch", self._build_batch_weights)
        random: Any = np.random if rng is None else rng
        x = np.asarray(states, dtype=np.float32).reshape(-1, self.state_dim)
        if weights["norm"] is not None:
            x = (x - weights["norm"][0]) / weights["norm"][1]
        n, rows = x.shape[0], np.arange(x.shape[0])
        current = np.asarray(current_options, dtype=np.int64).reshape(n)
        h = x
        for w, b in weights["controller"]:
            h = _elu_(h @ w + b)
        comp_w, comp_b, head_w, head_b = weights["components"]
        comp = _elu_(h @ comp_w + comp_b).reshape(n, self.num_options, -1)
        logits = (comp * head_w).sum(-1) + head_b  # [n, M]
        h = x
        for w, b in weights["termination"][:-1]:
            h = _elu_(h @ w + b)
        w, b = weights["termination"][-1]
        starts = current < 0
        termination_logits = (h @ w + b)[rows, np.maximum(current, 0)]
        beta = 1.0 / (1.0 + np.exp(-termination_logits))
        if deterministic:
            terminate = starts | (beta >= 0.5)
            chosen = logits.argmax(-1)
        else:
            terminate = starts | (random.random(n) < beta)
            probs = np.exp(logits - logits.max(-1, keepdims=True))
            cumulative = np.cumsum(probs / probs.sum(-1, keepdims=True), axis=-1)
            chosen = np.minimum((cumulative < random.random((n, 1))).sum(-1), self.num_options - 1)
        options = np.where(terminate, chosen, current)
        # pi^L of the executing option only: its slice of the first layer, then its own torso
        first_w, first_b = weights["low_first"]
        h = _elu_(np.einsum("ni,nih->nh", x, first_w[options]) + first_b[options])
        for w, b in weights["low_hidden"]:
            h = _elu_(np.einsum("ni,nio->no", h, w[options]) + b[options])
        w, b = weights["low_out"]
        out = np.einsum("ni,nio->no", h, w[options]) + b[options]
        a_dim = self.action_dim
        mean = np.tanh(out[:, :a_dim]) * weights["mean_scale"] + weights["mean_bias"]
        if deterministic:
            actions = mean
        else:
            log_min, log_range = weights["log_std"]
            log_std = log_min + log_range / (1.0 + np.exp(-out[:, a_dim:]))
            actions = mean + np.exp(log_std) * random.standard_normal((n, a_dim))
        return actions.astype(np.float32), options, terminate

    def _build_batch_weights(self) -> dict[str, Any]:
        # float32 copies laid out for [n, D] rows: [in, out] matrices (x @ W), pi^L's per-option layers as [M, in, out]
        # blocks (each row picks its option's), the normalisation statistics apart
        low = self.low_level
        if low.torso != "separate" or low.std_mode != "learned" or low.input_dims is not None:
            raise ValueError(
                "call-and-return acting in numpy supports the paper's pi^L (separate torsos, learned std, all inputs)"
            )

        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().numpy().astype(np.float32)

        def linears(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
            return [(arr(m.weight).T.copy(), arr(m.bias)) for m in seq if isinstance(m, nn.Linear)]

        controller = self.controller
        num_options, first = self.num_options, low.first
        first_w = arr(first.weight).reshape(num_options, -1, first.weight.shape[1]).transpose(0, 2, 1).copy()  # [M, in, H]
        normalizer = self.normalizer
        return {
            "norm": (arr(normalizer.mean), arr(normalizer.std)) if normalizer.enabled else None,
            "controller": linears(controller.torso),
            "components": (
                arr(controller.components.weight).T.copy(),
                arr(controller.components.bias),
                arr(controller.head_weight),
                arr(controller.head_bias),
            ),
            "termination": linears(self.termination.net),
            "low_first": (first_w, arr(first.bias).reshape(num_options, -1)),
            "low_hidden": [(arr(layer.weight), arr(layer.bias)[:, 0]) for layer in low.hidden],
            "low_out": (arr(low.out.weight), arr(low.out.bias)[:, 0]),
            "mean_scale": arr(low.action_scale) * low.mean_range,
            "mean_bias": arr(low.action_bias),
            "log_std": (low.log_std_min, low.log_std_max - low.log_std_min),
        }

    def _check_option(self, option: Any) -> int:
        index = int(option)
        if index != option or not 0 <= index < self.num_options:
            raise ValueError(f"option must be an integer in [0, {self.num_options}), got {option!r}")
        return index

    def _check_state_np(self, state: np.ndarray) -> np.ndarray:
        x = np.asarray(state, dtype=np.float32)
        if x.shape != (self.state_dim,):
            raise ValueError(f"expected a single option state of shape ({self.state_dim},), got {x.shape}")
        return x

    # ------------------------------------------------------------------------------------ the weight cache
    def mark_weights_changed(self) -> None:
        """Rebuild the numpy weight copies at the next numpy call.

        For writes to the weights that neither bump the tensors' version counters nor are an optimiser step (writes
        through ``.data``, say): version counters, ``.to()`` and optimiser steps over the module's parameters (fused
        ones included, see the module docstring) drop the copies themselves.
        """
        self._np_cache = None

    def _numpy_layout(self, name: str, build: Any) -> dict[str, Any]:
        """The weight copies of one layout (``"state"`` or ``"batch"``), built by ``build()`` on first use after a
        change of the weights."""
        tensors = self._cached_tensors
        if tensors is None:
            tensors = self._cached_tensors = [*self.parameters(), *self.buffers()]
        key = [id(self), *(t._version for t in tensors)]  # a deep copy (another id) builds and watches its own
        cache = self._np_cache
        if cache is None or key != self._np_cache_key:
            cache = self._np_cache = {}
            self._np_cache_key = key
            self._np_param_ids = frozenset(id(p) for p in self.parameters())
            with _WATCHED_LOCK:
                _WATCHED.add(self)
        layout = cache.get(name)
        if layout is None:
            layout = cache[name] = build()
        return layout

    def _numpy_weights(self) -> dict[str, Any]:
        """The weight copies for one state at a time (see :meth:`_build_state_weights`)."""
        return self._numpy_layout("state", self._build_state_weights)

    def _build_state_weights(self) -> dict[str, Any]:
        # float32 numpy copies of the weights, laid out for one state at a time: per layer a C-contiguous [out, in]
        # matrix (for matrix-vector products) and a bias; the input normalisation is folded into every first layer,
        # W ((x - mu) / sigma) + b = (W / sigma) x + (b - (W / sigma) mu), so no call normalises.
        def arr(t: torch.Tensor) -> np.ndarray:
            return t.detach().cpu().double().numpy()

        if self.normalizer.enabled:
            mean, inv_std = arr(self.normalizer.mean), 1.0 / arr(self.normalizer.std)
        else:
            mean, inv_std = np.zeros(self.state_dim), np.ones(self.state_dim)

        def layer(weight: np.ndarray, bias: np.ndarray, first: bool = False) -> tuple[np.ndarray, np.ndarray]:
            if first:
                weight = weight * inv_std
                bias = bias - weight @ mean
            return np.ascontiguousarray(weight, dtype=np.float32), np.ascontiguousarray(bias, dtype=np.float32)

        def linears(seq: nn.Sequential) -> list[tuple[np.ndarray, np.ndarray]]:
            modules = [m for m in seq if isinstance(m, nn.Linear)]
            return [layer(arr(m.weight), arr(m.bias), first=i == 0) for i, m in enumerate(modules)]

        low = self.low_level

        def full_width(weight: np.ndarray) -> np.ndarray:
            # a first layer over pi^L's input dims [out, len(dims)] as one over the whole state [out, D] (zero columns)
            if low.input_dims is None:
                return weight
            full = np.zeros((weight.shape[0], self.state_dim))
            full[:, low.input_dims] = weight
            return full

        low_layers = []
        frame = None
        categorical = getattr(self, "action_type", "box") == "discrete"
        if low.torso == "heading_frame":
            trunk = [m for m in low.trunk if isinstance(m, nn.Linear)]
            chain = [layer(arr(m.weight), arr(m.bias)) for m in trunk] + [layer(arr(low.heads.weight), arr(low.heads.bias))]
            low_layers = [chain] * self.num_options
            angles = arr(low.option_angles)
            frame = (
                frame_transform(low.torso),
                arr(low.frame_mean).astype(np.float32),
                arr(low.frame_std).astype(np.float32),
                np.stack([np.cos(angles), np.sin(angles)], axis=-1),
            )
        elif low.torso == "separate":
            width = low._first_width
            first_w = arr(low.first.weight).reshape(self.num_options, width, low.input_dim)
            first_b = arr(low.first.bias).reshape(self.num_options, width)
            for o in range(self.num_options):
                # _BatchedLinear stores [M, in, out]: transpose to [out, in]
                chain = [layer(full_width(first_w[o]), first_b[o], first=True)]
                chain += [layer(arr(m.weight)[o].T, arr(m.bias)[o, 0]) for m in [*low.hidden, low.out]]
                low_layers.append(chain)
        else:
            trunk = [m for m in low.trunk if isinstance(m, nn.Linear)]
            trunk_layers = [layer(full_width(arr(trunk[0].weight)), arr(trunk[0].bias), first=True)]
            trunk_layers += [layer(arr(m.weight), arr(m.bias)) for m in trunk[1:]]
            head_w = arr(low.heads.weight).reshape(self.num_options, low._head_dim, -1)
            head_b = arr(low.heads.bias).reshape(self.num_options, low._head_dim)
            low_layers = [[*trunk_layers, layer(head_w[o], head_b[o])] for o in range(self.num_options)]
        if categorical or low.std_mode == "learned":
            constant_log_std = None
        else:
            with torch.no_grad():  # [M, A]: the same at every state
                probe = torch.zeros(1, self.state_dim, device=low.action_scale.device)
                constant_log_std = low(probe)[1][0].cpu().numpy().astype(np.float32)
        termination = linears(self.termination.net)
        controller_torso = linears(self.controller.torso)
        components = layer(arr(self.controller.components.weight), arr(self.controller.components.bias))
        termination_out, termination = termination[-1], termination[:-1]
        first_layers = (
            [
                (
                    np.concatenate([termination[0][0], chain[0][0]]),
                    np.concatenate([termination[0][1], chain[0][1]]),
                    termination[0][0].shape[0],
                )
                for chain in low_layers
            ]
            if frame is None
            else []
        )
        cache = {
            "low": low_layers,
            "categorical": categorical,
            "mean_scale": None if categorical else (low.mean_range * arr(low.action_scale)).astype(np.float32),
            "action_bias": None if categorical else arr(low.action_bias).astype(np.float32),
            "log_std_min": None if categorical else np.float32(low.log_std_min),
            "log_std_range": None if categorical else np.float32(low.log_std_max - low.log_std_min),
            "constant_log_std": constant_log_std,
            "frame": frame,
            "termination": termination,
            "first_layers": first_layers,
            "termination_out": (termination_out[0], [float(b) for b in termination_out[1]]),
            "controller_torso": controller_torso,
            "controller_components": components,
            "controller_head_w": arr(self.controller.head_weight).astype(np.float32),
            "controller_head_b": arr(self.controller.head_bias).astype(np.float32),
        }
        return cache


def _elu_(x: np.ndarray) -> np.ndarray:
    """ELU computed in place on a fresh array (one state at a time, so allocation dominates the arithmetic)."""
    negative = np.minimum(x, 0.0)
    np.expm1(negative, out=negative)
    np.maximum(x, 0.0, out=x)
    x += negative
    return x
