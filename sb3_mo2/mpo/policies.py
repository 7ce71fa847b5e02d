"""MPO policies: a categorical actor pi(a|s) and a critic Q(s, .) with one output per action, each with a target copy."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, cast

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from torch import nn

from sb3_mo2.common.off_policy import fast_optimizer_kwargs

#: Paper appendix A: feed-forward modules (256, 256) with ELU for pi^C and Q.
DEFAULT_NET_ARCH = [256, 256]


class FlatParameters:
    """Parameters of a module re-pointed into one contiguous buffer (and their gradients into another).

    The optimizer, the gradient clip and the target update then each touch one tensor per network instead of one
    per layer, which matters for MPO's small, overhead-bound networks. ``param.data`` become views of ``data``;
    ``bind_grads()`` makes each ``param.grad`` a view of ``grad``, into which autograd accumulates in place
    (the mechanism behind DDP's ``gradient_as_bucket_view``).

    :param params: the parameters to flatten (same device and dtype)
    :param with_grad: also allocate the flat gradient buffer
    """

    def __init__(self, params: list[nn.Parameter], with_grad: bool = True) -> None:
        if not params:
            raise ValueError("FlatParameters needs at least one parameter")
        if len({(p.device, p.dtype) for p in params}) != 1:
            raise ValueError("FlatParameters needs all parameters on one device with one dtype")
        self.params = params
        self.data = th.cat([p.detach().reshape(-1) for p in params])
        self.grad = th.zeros_like(self.data) if with_grad else None
        self._slices = []
        offset = 0
        for param in params:
            self._slices.append((offset, offset + param.numel()))
            offset += param.numel()
        for param, (start, end) in zip(params, self._slices, strict=True):
            param.data = self.data[start:end].view_as(param)
        if with_grad:
            self.bind_grads()

    def bind_grads(self) -> None:
        """(Re)make every ``param.grad`` a view of ``grad`` and ``data.grad`` the flat gradient."""
        assert self.grad is not None
        for param, (start, end) in zip(self.params, self._slices, strict=True):
            param.grad = self.grad[start:end].view_as(param)
        self.data.grad = self.grad

    def grads_bound(self) -> bool:
        """Whether every ``param.grad`` is still a view of ``grad`` (autograd accumulates into it)."""
        assert self.grad is not None
        base = self.grad.data_ptr()
        size = self.grad.element_size()
        return self.data.grad is self.grad and all(
            param.grad is not None and param.grad.data_ptr() == base + start * size
            for param, (start, _) in zip(self.params, self._slices, strict=True)
        )


class DiscreteHead(BasePolicy):
    """Features extractor and MLP mapping observations to one output per discrete action, [B, |A|].

    The common body of ``CategoricalActor`` (logits) and ``DiscreteCritic`` (Q-values). The MLP is stored under the
    subclass's ``head_name`` ("logits_net" / "q_net"), which keeps the state_dict keys of saved models.

    :param observation_space: observation space
    :param action_space: Discrete action space
    :param features_extractor: network that maps observations to features
    :param features_dim: number of features
    :param net_arch: hidden layer sizes
    :param activation_fn: activation function
    :param normalize_images: divide image observations by 255
    """

    action_space: spaces.Discrete
    head_name: ClassVar[str] = "head"

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        net_arch: list[int],
        activation_fn: type[nn.Module] = nn.ELU,
        normalize_images: bool = True,
    ) -> None:
        super().__init__(
            observation_space, action_space, features_extractor=features_extractor, normalize_images=normalize_images
        )
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self.features_dim = features_dim
        setattr(self, self.head_name, nn.Sequential(*create_mlp(features_dim, int(action_space.n), net_arch, activation_fn)))

    def forward(self, obs: PyTorchObs) -> th.Tensor:
        """One output per action, [B, A].

        :param obs: observations
        :return: the outputs (logits for the actor, Q-values for the critic)
        """
        return getattr(self, self.head_name)(self.extract_features(obs, self.features_extractor))

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            {
                "net_arch": self.net_arch,
                "features_dim": self.features_dim,
                "activation_fn": self.activation_fn,
                "features_extractor": self.features_extractor,
            }
        )
        return data


class CategoricalActor(DiscreteHead):
    """pi(a|s) as logits over the discrete actions (``forward`` returns the logits, [B, A]); the parameters are
    :class:`DiscreteHead`'s."""

    head_name: ClassVar[str] = "logits_net"
    logits_net: nn.Sequential

    def _predict(
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        logits = self(observation)
        if action_masks is not None:  # unavailable actions get probability exactly 0
            logits = logits.masked_fill(~action_masks, float("-inf"))
        if deterministic:
            return logits.argmax(dim=-1)
        return th.multinomial(th.softmax(logits, dim=-1), 1).squeeze(-1)


class DiscreteCritic(DiscreteHead):
    """Q(s, .): one output per action (``forward`` returns the Q-values, [B, A]); the parameters are
    :class:`DiscreteHead`'s."""

    head_name: ClassVar[str] = "q_net"
    q_net: nn.Sequential

    def _predict(self, observation: PyTorchObs, deterministic: bool = True) -> th.Tensor:
        return self(observation).argmax(dim=-1)


class MPOPolicy(BasePolicy):
    """Actor, critic and their target networks for categorical MPO.

    :param observation_space: observation space
    :param action_space: Discrete action space
    :param lr_schedule: learning-rate schedule; ``optimizer`` has the parameter groups "actor" and "critic", both
        created with ``lr_schedule(1)`` (``MPO`` then applies its own ``critic_learning_rate`` to "critic")
    :param net_arch: hidden sizes shared by actor and critic, or ``dict(pi=[...], qf=[...])``
        (default (256, 256), the paper's)
    :param activation_fn: activation (default ELU, the paper's)
    :param features_extractor_class: features extractor (each network gets its own instance; None: the policy's
        ``default_features_extractor_class``, ``FlattenExtractor`` here, ``CombinedExtractor`` for
        :class:`MultiInputPolicy`, ``NatureCNN`` for :class:`CnnPolicy`)
    :param features_extractor_kwargs: its keyword arguments
    :param normalize_images: divide image observations by 255
    :param optimizer_class: optimizer class (Adam)
    :param optimizer_kwargs: extra optimizer arguments (Adam's fastest implementation is added where they choose none,
        :func:`~sb3_mo2.common.off_policy.fast_optimizer_kwargs`)
    """

    #: the features extractor when the caller names none
    default_features_extractor_class: ClassVar[type[BaseFeaturesExtractor]] = FlattenExtractor
    actor: CategoricalActor
    actor_target: CategoricalActor
    critic: DiscreteCritic
    critic_target: DiscreteCritic
    action_space: spaces.Discrete  # __init__ refuses other spaces

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Discrete,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ELU,
        features_extractor_class: type[BaseFeaturesExtractor] | None = None,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
    ) -> None:
        if not isinstance(action_space, spaces.Discrete):
            raise TypeError(f"MPOPolicy needs a Discrete action space, got {action_space}")
        if features_extractor_class is None:
            features_extractor_class = self.default_features_extractor_class
        super().__init__(
            observation_space,
            action_space,
            features_extractor_class,
            features_extractor_kwargs,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            normalize_images=normalize_images,
        )
        if net_arch is None:
            net_arch = [] if features_extractor_class == NatureCNN else list(DEFAULT_NET_ARCH)
        if isinstance(net_arch, dict):
            unknown = set(net_arch) - {"pi", "qf"}
            if unknown:
                raise ValueError(f"MPOPolicy net_arch dict accepts the keys 'pi' and 'qf', got {sorted(unknown)}")
            actor_arch, critic_arch = list(net_arch.get("pi", DEFAULT_NET_ARCH)), list(net_arch.get("qf", DEFAULT_NET_ARCH))
        else:
            actor_arch, critic_arch = list(net_arch), list(net_arch)
        self.net_arch = net_arch
        self.activation_fn = activation_fn
        self._net_args = {
            "observation_space": self.observation_space,
            "action_space": self.action_space,
            "activation_fn": self.activation_fn,
            "normalize_images": normalize_images,
        }
        self._actor_arch, self._critic_arch = actor_arch, critic_arch
        self._build(lr_schedule)

    def _build(self, lr_schedule: Schedule) -> None:
        self.actor = self.make_actor()
        self.actor_target = self.make_actor()
        self.actor_target.load_state_dict(self.actor.state_dict())
        self.critic = self.make_critic()
        self.critic_target = self.make_critic()
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.actor_target.set_training_mode(False)
        self.critic_target.set_training_mode(False)
        self.actor_target.requires_grad_(False)
        self.critic_target.requires_grad_(False)
        # One optimizer, one parameter group per network (MPO adds the duals as a third group): a single step per
        # update instead of one per network matters for these small, overhead-bound networks.
        self.optimizer = self._optimizer_class()(
            [
                {"params": list(self.actor.parameters()), "name": "actor"},
                {"params": list(self.critic.parameters()), "name": "critic"},
            ],
            lr=lr_schedule(1),
            **self._optimizer_kwargs(),
        )

    def flatten_parameters(self) -> None:
        """Put each network's trainable parameters in one flat buffer and rebuild ``optimizer`` over them.

        Call it after the policy is on its final device (``MPO`` does). The optimizer's parameter groups are then
        "actor" = [flat actor parameters] and "critic" = [flat critic parameters].
        """
        groups = {group.get("name"): group["lr"] for group in self.optimizer.param_groups}
        self.flat_actor = FlatParameters([p for p in self.actor.parameters() if p.requires_grad])
        self.flat_critic = FlatParameters([p for p in self.critic.parameters() if p.requires_grad])
        self.flat_actor_target = FlatParameters(
            [p for p, q in zip(self.actor_target.parameters(), self.actor.parameters(), strict=True) if q.requires_grad],
            with_grad=False,
        )
        self.flat_critic_target = FlatParameters(
            [p for p, q in zip(self.critic_target.parameters(), self.critic.parameters(), strict=True) if q.requires_grad],
            with_grad=False,
        )
        self.optimizer = self._optimizer_class()(
            [
                {"params": [self.flat_actor.data], "name": "actor", "lr": groups.get("actor", self.optimizer.defaults["lr"])},
                {
                    "params": [self.flat_critic.data],
                    "name": "critic",
                    "lr": groups.get("critic", self.optimizer.defaults["lr"]),
                },
            ],
            lr=self.optimizer.defaults["lr"],
            **self._optimizer_kwargs(),
        )

    def _optimizer_class(self) -> Callable[..., th.optim.Optimizer]:
        # SB3 types optimizer_class as type[Optimizer], whose own __init__ takes no lr; its subclasses do
        return cast(Callable[..., th.optim.Optimizer], self.optimizer_class)

    def _optimizer_kwargs(self) -> dict[str, Any]:
        return fast_optimizer_kwargs(self.optimizer_class, self.optimizer_kwargs)

    def _make_args(self, net_arch: list[int]) -> dict[str, Any]:
        args = self._update_features_extractor(self._net_args, features_extractor=None)
        args["net_arch"] = net_arch
        return args

    def make_actor(self) -> CategoricalActor:
        """A new actor with its own features extractor."""
        return CategoricalActor(**self._make_args(self._actor_arch)).to(self.device)

    def make_critic(self) -> DiscreteCritic:
        """A new critic with its own features extractor."""
        return DiscreteCritic(**self._make_args(self._critic_arch)).to(self.device)

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self._predict(obs, deterministic=deterministic)

    def _predict(
        self, observation: PyTorchObs, deterministic: bool = False, action_masks: th.Tensor | None = None
    ) -> th.Tensor:
        return self.actor._predict(observation, deterministic=deterministic, action_masks=action_masks)

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """SB3's ``predict`` with optional action masks (sb3-contrib's ``MaskablePPO`` signature).

        :param observation: the observation(s)
        :param state: unused, passed through
        :param episode_start: unused
        :param deterministic: the most probable available action instead of a sample
        :param action_masks: bool [n_actions] or [n_envs, n_actions], True where available, or None (no mask)
        :return: the action(s) and ``state``
        """
        if action_masks is None:
            return super().predict(observation, state, episode_start, deterministic)
        self.set_training_mode(False)
        obs_tensor, vectorized_env = self.obs_to_tensor(observation)
        n_actions = int(self.action_space.n)
        masks = np.asarray(action_masks, dtype=bool)
        if masks.shape[-1] != n_actions or masks.size % n_actions:
            raise ValueError(f"MPOPolicy.predict: action_masks must have {n_actions} entries per row, got shape {masks.shape}")
        masks = masks.reshape(-1, n_actions)
        if not masks.any(axis=1).all():
            raise ValueError("MPOPolicy.predict: every row of action_masks needs at least one available action")
        with th.no_grad():
            actions = self._predict(obs_tensor, deterministic, th.as_tensor(masks, device=self.device))
        shape = self.action_space.shape
        assert shape is not None  # gymnasium types Space.shape as optional; a Discrete space's is ()
        actions_np = actions.cpu().numpy().reshape((-1, *shape))
        if not vectorized_env:
            actions_np = actions_np.squeeze(axis=0)
        return actions_np, state

    def action_probabilities(self, observation: PyTorchObs) -> th.Tensor:
        """pi(.|s) of the online actor, [B, A].

        :param observation: observations (already on the policy's device)
        :return: probabilities
        """
        return th.softmax(self.actor(observation), dim=-1)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            {
                "net_arch": self.net_arch,
                "activation_fn": self.activation_fn,
                "lr_schedule": self._dummy_schedule,
                "optimizer_class": self.optimizer_class,
                "optimizer_kwargs": self.optimizer_kwargs,
                "features_extractor_class": self.features_extractor_class,
                "features_extractor_kwargs": self.features_extractor_kwargs,
                "normalize_images": self.normalize_images,
            }
        )
        return data

    def set_training_mode(self, mode: bool) -> None:
        """Put the online networks in training or evaluation mode (the targets stay in evaluation mode).

        :param mode: training mode if True
        """
        self.actor.set_training_mode(mode)
        self.critic.set_training_mode(mode)
        self.training = mode


MlpPolicy = MPOPolicy


class MultiInputPolicy(MPOPolicy):
    """MPO policy for Dict observations (``CombinedExtractor`` features); the parameters are :class:`MPOPolicy`'s."""

    default_features_extractor_class = CombinedExtractor


class CnnPolicy(MPOPolicy):
    """MPO policy for image observations (``NatureCNN`` features, then no hidden layers unless ``net_arch`` says), as
    sb3-contrib's discrete algorithms name it; the parameters are :class:`MPOPolicy`'s."""

    default_features_extractor_class = NatureCNN
