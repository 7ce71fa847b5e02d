"""Observation specs: how an env observation becomes the option state that pi^C, pi^L, beta and p~T see.

An :class:`ObservationSpec` is built from an observation space (a dataset's, or an env's) and saved with the options,
so that ``OptionEnv`` applies the same transformation to the env it runs in and refuses an env that does not fit:

- a flat ``Box``: the observation as it is (a ``Box`` of any shape is flattened);
- ``Discrete`` (and ``MultiDiscrete``): one-hot (one block per component); ``MultiBinary``: the bits as floats;
- a ``Dict``: the concatenation of chosen keys, in the order given. By default every key except goal keys
  (:data:`GOAL_KEYS`, e.g. ``desired_goal``): the options never see the goal (the paper: "goal location is not
  provided to the agent"), and naming a goal key is refused. ``Text`` entries (e.g. minigrid's ``mission``) are left
  out of the default; other spaces (``Tuple``, ``Graph``, ...) are refused with one line.

A key may be sliced, ``"observation[0:27]"`` (the flattened entry's dims 0 to 26). Two named presets give the maze
states of the paper (docs/design.md, "Environments and states"): ``"point"`` = ``observation`` (x, y, vx, vy) and
``"ant"`` = ``achieved_goal`` + ``observation[0:27]`` (x, y and the 27-dim proprioception; the slice also fits
AntMaze v5's default observation, whose contact forces follow the proprioception). More presets can be registered
(:func:`register_observation_preset`).

A spec may also say which state dims hold a planar position (``position_dims``, the presets' ``(0, 1)``): the
geometry metrics (bottleneck lifts, exploration depth), heading labels and p~T's default target use it; a spec without
it gets the metrics that apply to any data.

Written here rather than taken from ``gymnasium.spaces.utils.flatten`` because that function works on one sample at a
time (a dataset is read in whole-episode arrays), cannot select or slice keys and has no way to name goal keys.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

import gymnasium as gym
import numpy as np

__all__ = [
    "GOAL_KEYS",
    "ObservationPart",
    "ObservationSpec",
    "observation_presets",
    "register_observation_preset",
]

#: Dict keys that hold a goal: left out of the default spec, refused when named
GOAL_KEYS: tuple[str, ...] = ("desired_goal", "goal")
#: the space kinds a part can encode
PART_KINDS = ("box", "discrete", "multi_discrete", "multi_binary")
_KEY_PATTERN = re.compile(r"^(?P<key>[^\[\]]+?)(\[(?P<start>-?\d*):(?P<stop>-?\d*)\])?$")


def _space_text(space: Any) -> str:
    if isinstance(space, gym.spaces.Dict):
        return "Dict(" + ", ".join(f"{k}: {_space_text(v)}" for k, v in space.spaces.items()) + ")"
    if isinstance(space, gym.spaces.Discrete):
        return f"Discrete({int(space.n)})"
    shape = getattr(space, "shape", None)
    return f"{type(space).__name__}{tuple(shape) if shape is not None else ''}"


@dataclass(frozen=True)
class ObservationPart:
    """One entry of the option state: a Dict key (or the whole observation), encoded as floats.

    :param key: the Dict key; ``None`` for the whole observation of a non-Dict space
    :param kind: ``"box"``, ``"discrete"``, ``"multi_discrete"`` or ``"multi_binary"``
    :param size: the flattened size of the source entry (box / multi-binary; ``None``: any size of at least ``stop``)
    :param ndim: the rank of one source observation of the entry (box / multi-binary; used to tell batches apart)
    :param start: first dim of the flattened entry taken (box / multi-binary slices)
    :param stop: one past the last dim taken (``None``: to the end)
    :param n: the number of values of a discrete entry (its one-hot width)
    :param offset: the first value of a discrete entry (gymnasium's ``Discrete(n, start)``)
    :param nvec: the values per component of a multi-discrete entry
    """

    key: str | None
    kind: str = "box"
    size: int | None = None
    ndim: int = 1
    start: int = 0
    stop: int | None = None
    n: int = 0
    offset: int = 0
    nvec: tuple[int, ...] = ()

    @property
    def dim(self) -> int:
        """The number of state dims this part gives (``-1`` for a box of unknown size sliced to its end)."""
        if self.kind == "discrete":
            return self.n
        if self.kind == "multi_discrete":
            return int(sum(self.nvec))
        stop = self.stop if self.stop is not None else self.size
        if stop is None:
            return -1
        return max(0, stop - self.start)

    @property
    def label(self) -> str:
        """How the part is written in configs: ``observation``, ``observation[0:27]``."""
        name = self.key if self.key is not None else "<observation>"
        if self.kind in ("box", "multi_binary") and (self.start != 0 or self.stop is not None):
            return f"{name}[{self.start}:{'' if self.stop is None else self.stop}]"
        return name

    def to_dict(self) -> dict[str, Any]:
        """Plain values (what options files store)."""
        data: dict[str, Any] = {"key": self.key, "kind": self.kind}
        if self.kind in ("box", "multi_binary"):
            data.update(size=self.size, ndim=self.ndim, start=self.start, stop=self.stop)
        elif self.kind == "discrete":
            data.update(n=self.n, offset=self.offset)
        else:
            data.update(nvec=list(self.nvec))
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObservationPart:
        """The part of :meth:`to_dict`."""
        values = dict(data)
        if "nvec" in values:
            values["nvec"] = tuple(int(v) for v in values["nvec"])
        return cls(**values)

    # ------------------------------------------------------------------------------------------------ checks
    def check_space(self, space: Any, where: str) -> None:
        """Raise one ``ValueError`` line when ``space`` (this part's source entry) does not fit the part."""
        if self.kind == "discrete":
            if not isinstance(space, gym.spaces.Discrete):
                raise ValueError(f"{where} is {_space_text(space)}, the observation spec expects Discrete({self.n})")
            if int(space.n) != self.n or int(space.start) != self.offset:
                raise ValueError(
                    f"{where} is Discrete({int(space.n)}, start={int(space.start)}), the observation spec expects "
                    f"Discrete({self.n}, start={self.offset})"
                )
            return
        if self.kind == "multi_discrete":
            if not isinstance(space, gym.spaces.MultiDiscrete) or tuple(int(v) for v in space.nvec.ravel()) != self.nvec:
                raise ValueError(
                    f"{where} is {_space_text(space)}, the observation spec expects MultiDiscrete({list(self.nvec)})"
                )
            return
        wanted = gym.spaces.Box if self.kind == "box" else gym.spaces.MultiBinary
        if not isinstance(space, wanted):
            raise ValueError(f"{where} is {_space_text(space)}, the observation spec expects a {wanted.__name__}")
        size = int(np.prod(space.shape))
        if self.size is not None and size != self.size:
            hint = ""
            if size > self.size:
                hint = f"; name a slice of it in the spec, e.g. {self.key or '<observation>'}[0:{self.size}]"
            raise ValueError(f"{where} has {size} dims, the observation spec expects {self.size}{hint}")
        if self.stop is not None and size < self.stop:
            raise ValueError(f"{where} has {size} dims, the observation spec takes {self.label} (at least {self.stop})")

    # ---------------------------------------------------------------------------------------------- encoding
    def encode(self, value: Any) -> np.ndarray:
        """The part's float32 state dims of one observation entry, or of a batch of them: ``[..., dim]``."""
        if self.kind == "discrete":
            index = np.asarray(value)
            if index.dtype.kind not in "iub":
                if not np.all(np.isfinite(index)) or np.any(index != np.round(index)):
                    raise ValueError(f"{self.label}: a Discrete observation must hold integers, got {value!r}"[:200])
                index = index.astype(np.int64)
            index = index.astype(np.int64) - self.offset
            if index.size and (index.min() < 0 or index.max() >= self.n):
                raise ValueError(
                    f"{self.label}: Discrete({self.n}) value out of range in {np.unique(index + self.offset)[:8]}"
                )
            return np.eye(self.n, dtype=np.float32)[index]
        if self.kind == "multi_discrete":
            index = np.asarray(value).astype(np.int64)
            blocks = [np.eye(n, dtype=np.float32)[index[..., i]] for i, n in enumerate(self.nvec)]
            return np.concatenate(blocks, axis=-1)
        array = np.asarray(value, dtype=np.float32)
        if self.ndim == 0:
            array = array[..., None]
        elif self.ndim > 1:
            array = array.reshape(*array.shape[: array.ndim - self.ndim], -1)
        if self.start == 0 and self.stop is None:
            return array
        return array[..., self.start : self.stop]


def _parse_part_name(text: str) -> tuple[str, int, int | None]:
    match = _KEY_PATTERN.match(text.strip())
    if match is None:
        raise ValueError(f"observation spec: cannot read key {text!r}; write a key or a slice such as 'observation[0:27]'")
    start = match.group("start")
    stop = match.group("stop")
    if (start is not None and start.startswith("-")) or (stop is not None and stop.startswith("-")):
        raise ValueError(f"observation spec: slice bounds must be >= 0 in {text!r}")
    begin = int(start) if start else 0
    end = int(stop) if stop else None
    if end is not None and end <= begin:
        raise ValueError(f"observation spec: the slice of {text!r} is empty")
    return match.group("key").strip(), begin, end


def _part_for(key: str | None, space: Any, start: int = 0, stop: int | None = None, where: str = "") -> ObservationPart:
    where = where or (f"observation key {key!r}" if key is not None else "the observation")
    if isinstance(space, gym.spaces.Discrete):
        if start or stop is not None:
            raise ValueError(f"observation spec: {where} is Discrete; a slice applies to Box entries only")
        return ObservationPart(key, "discrete", n=int(space.n), offset=int(space.start))
    if isinstance(space, gym.spaces.MultiDiscrete):
        if start or stop is not None:
            raise ValueError(f"observation spec: {where} is MultiDiscrete; a slice applies to Box entries only")
        return ObservationPart(key, "multi_discrete", nvec=tuple(int(v) for v in np.asarray(space.nvec).ravel()))
    if isinstance(space, (gym.spaces.Box, gym.spaces.MultiBinary)):
        kind = "box" if isinstance(space, gym.spaces.Box) else "multi_binary"
        size = int(np.prod(space.shape))
        if stop is not None and stop > size:
            raise ValueError(f"observation spec: {where} has {size} dims, the slice [{start}:{stop}] goes beyond them")
        if start >= size:
            raise ValueError(f"observation spec: {where} has {size} dims, the slice starts at {start}")
        return ObservationPart(key, kind, size=size, ndim=len(space.shape), start=start, stop=stop)
    raise ValueError(
        f"observation spec: {where} is {_space_text(space)}, which cannot be an option state "
        "(Box, Discrete, MultiDiscrete and MultiBinary entries can)"
    )


class ObservationSpec:
    """How env observations become option states (see the module docstring).

    :param parts: the entries, in order
    :param position_dims: the state dims that hold a planar position (x, y), if any
    :param name: the preset's name (``"point"``, ``"ant"``), ``None`` for a spec built from a space
    """

    def __init__(
        self, parts: Sequence[ObservationPart], position_dims: Sequence[int] | None = None, name: str | None = None
    ) -> None:
        self.parts = tuple(parts)
        if not self.parts:
            raise ValueError("observation spec: it takes no key at all; name at least one")
        if len(self.parts) > 1 and any(p.key is None for p in self.parts):
            raise ValueError("observation spec: a non-Dict observation is one part; Dict keys are the others")
        self.name = name
        self.position_dims = None if position_dims is None else tuple(int(d) for d in position_dims)
        dim = self.dim
        if (
            self.position_dims is not None
            and dim > 0
            and (len(self.position_dims) != 2 or any(not 0 <= d < dim for d in self.position_dims))
        ):
            raise ValueError(
                f"observation spec: position_dims must be two dims of the {dim}-dim state, got {list(self.position_dims)}"
            )

    # ------------------------------------------------------------------------------------------- building
    @classmethod
    def from_space(
        cls,
        space: gym.Space,
        keys: Sequence[str] | None = None,
        position_dims: Sequence[int] | None = None,
    ) -> ObservationSpec:
        """The spec of an observation space: a non-Dict space as it is, a Dict as its keys (``keys``, or every key
        but the goal keys and Text entries).

        :param space: the observation space (a dataset's ``observation_space`` or an env's)
        :param keys: the Dict keys to concatenate, in order; ``"key[a:b]"`` takes dims a..b-1 of the flattened entry
        :param position_dims: the state dims holding a planar position (x, y), if any
        :raises ValueError: one line naming an unknown key, a goal key or an entry that cannot be encoded
        """
        if not isinstance(space, gym.spaces.Dict):
            if keys:
                raise ValueError(
                    f"observation spec: keys {list(keys)} name Dict keys, but the observation space is {_space_text(space)}"
                )
            return cls([_part_for(None, space)], position_dims)
        if keys is None:
            chosen = [k for k, sub in space.spaces.items() if k not in GOAL_KEYS and not isinstance(sub, gym.spaces.Text)]
            if not chosen:
                raise ValueError(f"observation spec: {_space_text(space)} has no key but goal keys; name the keys")
            return cls([_part_for(k, space[k]) for k in chosen], position_dims)
        if isinstance(keys, str):
            keys = [keys]
        parts = []
        for text in keys:
            key, start, stop = _parse_part_name(str(text))
            if key in GOAL_KEYS:
                raise ValueError(
                    f"observation spec: {key!r} is a goal key, which options never see (the paper's setting); "
                    f"leave it out (keys of this space: {', '.join(space.spaces)})"
                )
            if key not in space.spaces:
                raise ValueError(f"observation spec: unknown key {key!r}; the observation's keys: {', '.join(space.spaces)}")
            parts.append(_part_for(key, space[key], start, stop))
        return cls(parts, position_dims)

    @classmethod
    def preset(cls, name: str) -> ObservationSpec:
        """A registered preset (:func:`observation_presets`): ``"point"`` or ``"ant"`` (the paper's maze states).

        :raises ValueError: an unknown name (the message lists the presets)
        """
        if name not in _PRESETS:
            raise ValueError(f"unknown observation preset {name!r}; the presets: {', '.join(sorted(_PRESETS))}")
        return _PRESETS[name]()

    @classmethod
    def resolve(cls, value: Any, space: gym.Space | None = None) -> ObservationSpec:
        """The spec that a setting names, checked against ``space`` when given.

        :param value: ``None`` (the default spec of ``space``), a preset name, a mapping ``{keys: [...],
            position_dims: [...]}`` (or ``{preset: name}``, or :meth:`to_dict`'s form), a list of keys, or a spec
        :param space: the observation space it must fit (needed for ``None`` and key lists)
        :raises ValueError: one line naming the problem
        """
        if isinstance(value, ObservationSpec):
            spec = value
        elif isinstance(value, str):
            spec = cls.preset(value)
        elif isinstance(value, Mapping) and "parts" in value:
            spec = cls.from_dict(value)
        elif isinstance(value, Mapping):
            unknown = sorted(set(value) - {"keys", "position_dims", "preset"})
            if unknown:
                raise ValueError(f"observation spec: unknown entries {unknown}; use keys, position_dims or preset")
            if "preset" in value:
                if "keys" in value:
                    raise ValueError("observation spec: give either a preset or keys, not both")
                spec = cls.preset(str(value["preset"]))
                if value.get("position_dims") is not None:
                    spec = ObservationSpec(spec.parts, value["position_dims"], spec.name)
            else:
                if space is None:
                    raise ValueError("observation spec: keys need the observation space to build from")
                spec = cls.from_space(space, value.get("keys"), value.get("position_dims"))
        elif value is None or (isinstance(value, Sequence) and not isinstance(value, (str, bytes))):
            if space is None:
                raise ValueError("observation spec: the default spec needs the observation space to build from")
            spec = cls.from_space(space, None if value is None else list(value))
        else:
            raise ValueError(f"observation spec: expected a preset name, a mapping or a list of keys, got {value!r}")
        if space is not None:
            spec.check_space(space, "the observation space")
            spec = spec.fitted(space)
        return spec

    def fitted(self, space: gym.Space) -> ObservationSpec:
        """The same spec with the sizes of ``space``'s entries filled in where the spec left them open and takes the
        whole entry, so that an env whose entry has another size is refused later. A slice (``observation[0:27]``)
        stays open: it fits any entry of at least that many dims."""
        parts = []
        for part in self.parts:
            if part.kind in ("box", "multi_binary") and part.size is None and part.stop is None:
                sub = space if part.key is None else cast(gym.spaces.Dict, space)[part.key]
                assert sub.shape is not None  # a Box or MultiBinary entry (the spec's kind)
                part = ObservationPart(part.key, part.kind, int(np.prod(sub.shape)), len(sub.shape), part.start, part.stop)
            parts.append(part)
        return ObservationSpec(parts, self.position_dims, self.name)

    # -------------------------------------------------------------------------------------------------- info
    @property
    def dim(self) -> int:
        """D, the option state's dimension (``-1`` while a preset's open-ended slice is not fitted to a space)."""
        dims = [p.dim for p in self.parts]
        return -1 if any(d < 0 for d in dims) else int(sum(dims))

    @property
    def keys(self) -> tuple[str | None, ...]:
        """The source keys, in order (``(None,)`` for a non-Dict observation)."""
        return tuple(p.key for p in self.parts)

    @property
    def state_space(self) -> gym.spaces.Box:
        """The Box of option states."""
        if self.dim < 0:
            raise ValueError(f"observation spec {self.describe()} is not fitted to a space yet (its size is open)")
        return gym.spaces.Box(-np.inf, np.inf, shape=(self.dim,), dtype=np.float32)

    def describe(self) -> str:
        """One line: ``achieved_goal (2) + observation[0:27] (27) = 29 dims``."""
        items = " + ".join(f"{p.label} ({p.dim if p.dim >= 0 else '?'})" for p in self.parts)
        text = f"{items} = {self.dim} dims" if self.dim >= 0 else items
        if self.name:
            text = f"preset {self.name!r}: {text}"
        if self.position_dims is not None:
            text += f", position dims {list(self.position_dims)}"
        return text

    def __repr__(self) -> str:
        return f"ObservationSpec({self.describe()})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ObservationSpec) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))

    # ------------------------------------------------------------------------------------------------ checks
    def check_space(self, space: gym.Space, what: str = "the env's observation space") -> None:
        """Raise one ``ValueError`` line when observations of ``space`` cannot give this spec's state.

        :param space: the observation space to check (an env's, a dataset's)
        :param what: how the message names it
        """
        is_dict = isinstance(space, gym.spaces.Dict)
        if self.parts[0].key is None:
            if is_dict:
                raise ValueError(
                    f"{what} is {_space_text(space)}, but the options were trained on a non-Dict observation "
                    f"({self.describe()})"
                )
            self.parts[0].check_space(space, what)
            return
        if not is_dict:
            raise ValueError(
                f"{what} is {_space_text(space)}, but the options' state is made of Dict keys ({self.describe()})"
            )
        assert isinstance(space, gym.spaces.Dict)
        for part in self.parts:
            if part.key not in space.spaces:
                raise ValueError(
                    f"{what} has no key {part.key!r} (its keys: {', '.join(space.spaces)}); the options' state: "
                    f"{self.describe()}"
                )
            part.check_space(space[part.key], f"{what}'s key {part.key!r}")

    # --------------------------------------------------------------------------------------------- encoding
    def __call__(self, obs: Any) -> np.ndarray:
        """The option state of one observation, or of a batch (``[..., D]`` float32); a Dict observation as a dict of
        (stacked) arrays.

        :raises TypeError: a Dict spec given a non-dict observation, or the reverse
        :raises ValueError: a missing key, or an entry whose shape does not fit
        """
        if self.parts[0].key is None:
            if isinstance(obs, Mapping):
                raise TypeError(f"expected a {self.parts[0].kind} observation, got a dict with keys {list(obs)}")
            state = self.parts[0].encode(obs)
        else:
            if not isinstance(obs, Mapping):
                raise TypeError(
                    f"expected a dict observation with keys {[p.key for p in self.parts]}, got {type(obs).__name__}"
                )
            missing = [p.key for p in self.parts if p.key not in obs]
            if missing:
                raise ValueError(f"the observation has no key {missing[0]!r} (its keys: {', '.join(map(str, obs))})")
            blocks = [p.encode(obs[p.key]) for p in self.parts]
            try:
                state = np.concatenate(blocks, axis=-1) if len(blocks) > 1 else blocks[0]
            except ValueError as exc:
                shapes = ", ".join(f"{p.label} {b.shape}" for p, b in zip(self.parts, blocks))
                raise ValueError(f"the observation's entries do not stack into one state ({shapes})") from exc
        dim = self.dim
        if dim >= 0 and state.shape[-1] != dim:
            raise ValueError(
                f"this observation gives a {state.shape[-1]}-dim state, the options' spec has {dim}: {self.describe()}"
            )
        return np.ascontiguousarray(state, dtype=np.float32)

    # ---------------------------------------------------------------------------------------- serialisation
    def to_dict(self) -> dict[str, Any]:
        """Plain values (what options files and checkpoints store)."""
        data: dict[str, Any] = {"parts": [p.to_dict() for p in self.parts]}
        if self.position_dims is not None:
            data["position_dims"] = list(self.position_dims)
        if self.name is not None:
            data["name"] = self.name
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObservationSpec:
        """The spec of :meth:`to_dict`."""
        try:
            parts = [ObservationPart.from_dict(p) for p in data["parts"]]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"not an observation spec: {dict(data)!r}"[:300]) from exc
        for part in parts:
            if part.kind not in PART_KINDS:
                raise ValueError(f"observation spec: unknown part kind {part.kind!r}")
        return cls(parts, data.get("position_dims"), data.get("name"))

    def copy(self) -> ObservationSpec:
        """An independent copy."""
        return ObservationSpec.from_dict(copy.deepcopy(self.to_dict()))


# ---------------------------------------------------------------------------------------------------- presets
_PRESETS: dict[str, Callable[[], ObservationSpec]] = {}


def register_observation_preset(name: str, build: Callable[[], ObservationSpec]) -> None:
    """Register a named spec (configs and files may then name it, ``observation: <name>``).

    :param name: the preset's name
    :param build: returns the spec (its ``name`` is set to ``name``)
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"a preset needs a name, got {name!r}")

    def named() -> ObservationSpec:
        spec = build()
        return ObservationSpec(spec.parts, spec.position_dims, name)

    _PRESETS[name] = named


def observation_presets() -> list[str]:
    """The registered preset names."""
    return sorted(_PRESETS)


#: the point maze state (docs/design.md): obs["observation"] = (x, y, vx, vy)
register_observation_preset(
    "point", lambda: ObservationSpec([ObservationPart("observation", "box", size=4, ndim=1)], position_dims=(0, 1))
)
#: the four-rooms state: x, y and the direction one-hot (sb3_mo2/FourRooms-v0; the goal is left out)
register_observation_preset(
    "fourrooms",
    lambda: ObservationSpec(
        [ObservationPart("position", "box", size=2, ndim=1), ObservationPart("direction", "discrete", n=4)],
        position_dims=(0, 1),
    ),
)
#: the ant maze state (the D4RL layout): xy, then the 27-dim proprioception (AntMaze v5's contact forces sliced off)
register_observation_preset(
    "ant",
    lambda: ObservationSpec(
        [
            ObservationPart("achieved_goal", "box", size=2, ndim=1),
            ObservationPart("observation", "box", size=None, ndim=1, start=0, stop=27),
        ],
        position_dims=(0, 1),
    ),
)
