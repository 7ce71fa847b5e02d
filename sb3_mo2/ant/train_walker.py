"""Train the ant walker with SAC, resumably, and export its actor.

Usage::

    python -m sb3_mo2.ant.train_walker --config zoo_configs/ant_walker.yml --run-dir ant_walker_run
    python -m sb3_mo2.ant.train_walker --run-dir ant_walker_run --export            # latest checkpoint -> weights/

Training writes an atomic checkpoint (SB3 model zip with optimisers and step count, the replay buffer, the RNG
states) every ``checkpoint_freq`` steps to ``<run-dir>/checkpoints/step_{N}/`` and points ``latest.json`` at it.
Running the same command again resumes from the latest complete checkpoint (the configuration saved in the run
directory wins over ``--config``, so a resumed run cannot silently change its hyperparameters). The episode that
was running at the interruption is dropped (its transitions stay in the buffer); a fresh episode starts on resume.
SIGTERM / SIGINT write a checkpoint before exiting.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import pickle
import random
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from tqdm import tqdm

from sb3_mo2.ant.walker_env import AntDirectionEnv

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
WEIGHTS_FORMAT = "sb3_mo2.ant_walker"
WEIGHTS_VERSION = 1
OBS_LAYOUT = "heading_frame_v1"

_CONFIG_NAME = "config.yml"
_LATEST_NAME = "latest.json"


# ----------------------------------------------------------------------------------------------------------------
# configuration
# ----------------------------------------------------------------------------------------------------------------
def load_config(path: str | os.PathLike) -> dict[str, Any]:
    """Read a walker training config (see ``zoo_configs/ant_walker.yml``).

    :param path: YAML file, or the name of a packaged config (``ant_walker``; :mod:`sb3_mo2.common.configs`)
    :return: the config dict, with its required keys checked
    """
    if not os.path.isfile(path):
        from sb3_mo2.common.configs import config_file

        path = config_file(path)
    with open(path) as f:
        config = yaml.safe_load(f)
    if not isinstance(config, dict):
        raise ValueError(f"{path}: expected a mapping at the top level")
    missing = [k for k in ("total_timesteps", "checkpoint_freq", "env", "sac") if k not in config]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}")
    if int(config["checkpoint_freq"]) < 1:
        raise ValueError(f"{path}: checkpoint_freq must be >= 1")
    return config


def make_env(env_config: dict[str, Any], seed: int | None = None) -> VecEnv:
    """A one-env DummyVecEnv of a monitored :class:`AntDirectionEnv`."""
    kwargs = dict(env_config)
    if "healthy_z_range" in kwargs:
        kwargs["healthy_z_range"] = tuple(kwargs["healthy_z_range"])
    venv = DummyVecEnv([lambda: Monitor(AntDirectionEnv(**kwargs), info_keywords=())])
    if seed is not None:
        venv.seed(seed)
    return venv


# ----------------------------------------------------------------------------------------------------------------
# checkpoints
# ----------------------------------------------------------------------------------------------------------------
def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _walker_envs(venv: VecEnv) -> list[AntDirectionEnv]:
    return [e.unwrapped for e in venv.envs]  # type: ignore[attr-defined]


def rng_state(venv: VecEnv) -> dict[str, Any]:
    """Every random state the training loop uses besides the model's own (python, numpy, torch, the envs)."""
    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "envs": [
            {"env": e.np_random.bit_generator.state, "ant": e.ant.np_random.bit_generator.state} for e in _walker_envs(venv)
        ],
    }


def set_rng_state(state: dict[str, Any], venv: VecEnv) -> None:
    """Restore what :func:`rng_state` saved."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])
    for env, env_state in zip(_walker_envs(venv), state["envs"], strict=True):
        env.np_random.bit_generator.state = env_state["env"]
        env.ant.np_random.bit_generator.state = env_state["ant"]


def latest_checkpoint(run_dir: str | os.PathLike) -> tuple[Path, int] | None:
    """The latest complete checkpoint of a run: (its directory, its step count), or None."""
    root = Path(run_dir) / "checkpoints"
    latest = root / _LATEST_NAME
    if latest.exists():
        info = json.loads(latest.read_text())
        path = root / info["dir"]
        if (path / "meta.json").exists():
            return path, int(info["num_timesteps"])
    # fall back to the newest directory that finished writing (meta.json is written last)
    done = [(int(p.name.split("_")[1]), p) for p in root.glob("step_*") if (p / "meta.json").exists()]
    if not done:
        return None
    step, path = max(done)
    return path, step


def save_checkpoint(model: SAC, run_dir: str | os.PathLike, keep: int = 2) -> Path:
    """Write model + replay buffer + RNG states atomically; keep only the ``keep`` newest checkpoints.

    :return: the checkpoint directory
    """
    root = Path(run_dir) / "checkpoints"
    root.mkdir(parents=True, exist_ok=True)
    step = int(model.num_timesteps)
    final = root / f"step_{step}"
    tmp = root / f".tmp_step_{step}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay_buffer.pkl")
    with open(tmp / "rng.pkl", "wb") as f:
        pickle.dump(rng_state(model.get_env()), f)
    meta = {"num_timesteps": step, "episode_num": int(model._episode_num), "time": time.time()}
    (tmp / "meta.json").write_text(json.dumps(meta))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    _atomic_write_text(root / _LATEST_NAME, json.dumps({"dir": final.name, "num_timesteps": step}))
    others = sorted((int(p.name.split("_")[1]), p) for p in root.glob("step_*") if p != final)
    for _, old in others[: max(0, len(others) - (keep - 1))]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(path: Path, venv: VecEnv, run_dir: Path, device: str) -> SAC:
    """Rebuild the SAC model, its replay buffer and the RNG states from a checkpoint directory."""
    model = SAC.load(path / "model.zip", env=venv, device=device, tensorboard_log=str(run_dir / "tb"))
    model.load_replay_buffer(path / "replay_buffer.pkl")
    with open(path / "rng.pkl", "rb") as f:
        set_rng_state(pickle.load(f), venv)
    # the pickled last observation belongs to the interrupted episode: start a fresh one
    model._last_obs = None  # type: ignore[assignment]
    model._last_original_obs = None
    return model


# ----------------------------------------------------------------------------------------------------------------
# export
# ----------------------------------------------------------------------------------------------------------------
def actor_weights(model: SAC, env_config: dict[str, Any], final: bool = False) -> dict[str, Any]:
    """The SAC actor as a plain dict (tensors, numbers, strings) that :class:`sb3_mo2.ant.walker.AntWalker` loads."""
    actor = model.actor
    if actor.use_sde:
        raise ValueError("exporting a gSDE actor is not supported; train with use_sde=False")
    state = {k: v.detach().cpu().clone() for k, v in actor.state_dict().items() if not k.startswith("features_extractor")}
    activation = actor.latent_pi[1].__class__.__name__ if len(actor.latent_pi) > 1 else "ReLU"
    return {
        "format": WEIGHTS_FORMAT,
        "version": WEIGHTS_VERSION,
        "obs_layout": OBS_LAYOUT,
        "state_dict": state,
        "net_arch": [int(x) for x in actor.net_arch],
        "activation": activation,
        "obs_dim": int(model.observation_space.shape[0]),
        "action_dim": int(model.action_space.shape[0]),
        "action_low": [float(x) for x in model.action_space.low],
        "action_high": [float(x) for x in model.action_space.high],
        "num_timesteps": int(model.num_timesteps),
        "final": bool(final),
        "env_config": json.loads(json.dumps(env_config)),
    }


def export_weights(model: SAC, env_config: dict[str, Any], out: str | os.PathLike, final: bool = False) -> Path:
    """Write :func:`actor_weights` to ``out`` with ``torch.save`` (atomically)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    torch.save(actor_weights(model, env_config, final=final), tmp)
    os.replace(tmp, out)
    return out


# ----------------------------------------------------------------------------------------------------------------
# training
# ----------------------------------------------------------------------------------------------------------------
class WalkerTrainingCallback(BaseCallback):
    """Checkpoints, periodic exports, walker statistics for tensorboard, a tqdm bar, and a clean stop on SIGTERM.

    :param run_dir: the run directory
    :param config: the training config
    :param total_timesteps: the step count the run aims at
    :param progress_bar: show tqdm
    :param stats_every: steps between ``walker/*`` statistics
    """

    def __init__(
        self,
        run_dir: Path,
        config: dict[str, Any],
        total_timesteps: int,
        progress_bar: bool = True,
        stats_every: int = 1000,
    ) -> None:
        super().__init__(verbose=0)
        self.run_dir = run_dir
        self.config = config
        self.total_timesteps = int(total_timesteps)
        self.checkpoint_freq = int(config["checkpoint_freq"])
        self.export_freq = int(config.get("export_freq", 0) or 0)
        self.keep = int(config.get("keep_checkpoints", 2))
        self.progress_bar = progress_bar
        self.stats_every = stats_every
        self.stop_requested = False
        self.stopped = False
        self._last_saved = -1
        self._last_export = -1
        self._bar: tqdm | None = None
        self._vel: list[float] = []
        self._episodes = 0
        self._falls = 0
        self._t0 = time.time()
        self._n0 = 0

    def _on_training_start(self) -> None:
        self._n0 = self._last_saved = self._last_export = self.num_timesteps
        self._t0 = time.time()
        if self.progress_bar:
            self._bar = tqdm(
                total=self.total_timesteps,
                initial=self.num_timesteps,
                unit="step",
                mininterval=30.0,
                smoothing=0.05,
                ascii=True,
                file=sys.stderr,
            )

    def steps_per_second(self) -> float:
        return (self.num_timesteps - self._n0) / max(time.time() - self._t0, 1e-9)

    def _on_rollout_start(self) -> None:
        # A rollout starts right after the previous one's gradient steps, and its transitions are all stored by now:
        # the one point where model, replay buffer and step count agree exactly.
        n = self.num_timesteps
        if n > self._last_saved and (n % self.checkpoint_freq == 0 or self.stop_requested):
            path = save_checkpoint(self.model, self.run_dir, keep=self.keep)
            self._last_saved = n
            ep_rew = [ep["r"] for ep in self.model.ep_info_buffer] if self.model.ep_info_buffer else []
            print(
                f"[checkpoint] {path} | {self.steps_per_second():.1f} steps/s | "
                f"ep_rew_mean {np.mean(ep_rew) if ep_rew else float('nan'):.1f}",
                flush=True,
            )
        if self.export_freq and n % self.export_freq == 0 and n > self._last_export:
            export_weights(self.model, self.config["env"], self.run_dir / "exports" / f"walker_step{n}.pt")
            self._last_export = n
        if self.stop_requested:
            self.stopped = True

    def _on_step(self) -> bool:
        if self._bar is not None:
            self._bar.update(1)
        for info, done in zip(self.locals["infos"], self.locals["dones"], strict=True):
            self._vel.append(float(info["velocity_along_direction"]))
            if done:
                self._episodes += 1
                self._falls += int(info["fell"])
        if self.num_timesteps % self.stats_every == 0 and self._vel:
            self.logger.record("walker/velocity_along_direction", float(np.mean(self._vel)))
            self.logger.record("walker/steps_per_second", self.steps_per_second())
            self._vel.clear()
            if self._episodes:
                self.logger.record("walker/fall_rate", self._falls / self._episodes)
                self._episodes = self._falls = 0
        # after a stop request the checkpoint was written at this rollout's start; this step is discarded
        return not self.stopped

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()


def train(
    config_path: str | os.PathLike | None,
    run_dir: str | os.PathLike,
    total_timesteps: int | None = None,
    progress_bar: bool = True,
) -> SAC:
    """Train (or resume) the walker in ``run_dir``.

    :param config_path: YAML config; optional when resuming (the run directory keeps its own copy)
    :param run_dir: run directory (checkpoints, tensorboard logs, exports)
    :param total_timesteps: overrides the config's ``total_timesteps`` (e.g. to extend a finished run)
    :param progress_bar: show a tqdm bar
    :return: the trained model
    """
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    # one trainer per run directory: the lock is held until this process exits
    with open(run_dir / "train.lock", "a+") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.seek(0)
            pid = lock.read().strip() or "?"
            raise RuntimeError(f"{run_dir} is already being trained by another process (pid {pid})") from None
        lock.seek(0)
        lock.truncate()
        lock.write(str(os.getpid()))
        lock.flush()
        try:
            return _train(run_dir, config_path, total_timesteps, progress_bar)
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _train(run_dir: Path, config_path: str | os.PathLike | None, total_timesteps: int | None, progress_bar: bool) -> SAC:
    saved = run_dir / _CONFIG_NAME
    if saved.exists():
        config = load_config(saved)
        if config_path is not None and load_config(config_path) != config:
            print(f"[resume] {config_path} differs from {saved}; the run keeps its saved config", flush=True)
    elif config_path is not None:
        config = load_config(config_path)
        _atomic_write_text(saved, yaml.safe_dump(config, sort_keys=False))
    else:
        raise ValueError(f"no config given and none saved in {run_dir}")
    if total_timesteps is not None:
        config["total_timesteps"] = int(total_timesteps)
    total = int(config["total_timesteps"])
    device = str(config.get("device", "cpu"))
    seed = int(config.get("seed", 0))

    ckpt = latest_checkpoint(run_dir)
    venv = make_env(config["env"], seed=None if ckpt else seed)
    if ckpt is not None:
        path, step = ckpt
        print(f"[resume] from {path} at step {step}", flush=True)
        model = load_checkpoint(path, venv, run_dir, device)
    else:
        sac_kwargs = dict(config["sac"])
        model = SAC("MlpPolicy", venv, seed=seed, device=device, tensorboard_log=str(run_dir / "tb"), verbose=0, **sac_kwargs)
        print(f"[start] new run in {run_dir}", flush=True)

    callback = WalkerTrainingCallback(run_dir, config, total, progress_bar=progress_bar)

    def _request_stop(signum: int, frame: Any) -> None:
        print(f"[signal {signum}] checkpointing at the next step and stopping", flush=True)
        callback.stop_requested = True

    old_handlers = {s: signal.signal(s, _request_stop) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        remaining = total - int(model.num_timesteps)
        if remaining > 0:
            model.learn(remaining, callback=callback, reset_num_timesteps=False, tb_log_name="sac", log_interval=4)
    finally:
        for s, h in old_handlers.items():
            signal.signal(s, h)
    done = int(model.num_timesteps) >= total and not callback.stopped
    if callback.stopped:
        print(f"[stopped] resume from {latest_checkpoint(run_dir)[0]} with the same command", flush=True)
    elif done:
        if (latest_checkpoint(run_dir) or (None, -1))[1] != model.num_timesteps:
            save_checkpoint(model, run_dir, keep=int(config.get("keep_checkpoints", 2)))
        out = export_weights(model, config["env"], run_dir / "exports" / f"walker_step{model.num_timesteps}.pt", final=True)
        print(f"[done] {model.num_timesteps} steps; final weights {out}", flush=True)
    return model


def export_latest(run_dir: str | os.PathLike, out: str | os.PathLike | None = None) -> Path:
    """Export the actor of the run's latest checkpoint (to ``sb3_mo2/ant/weights/walker_step{N}.pt`` by default)."""
    run_dir = Path(run_dir)
    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise FileNotFoundError(f"no checkpoint in {run_dir / 'checkpoints'}")
    path, step = ckpt
    config = load_config(run_dir / _CONFIG_NAME)
    model = SAC.load(path / "model.zip", device="cpu", buffer_size=1)
    final = step >= int(config["total_timesteps"])
    out = Path(out) if out is not None else WEIGHTS_DIR / f"walker_step{step}.pt"
    return export_weights(model, config["env"], out, final=final)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=None, help="YAML config (zoo_configs/ant_walker.yml); optional on resume")
    parser.add_argument("--run-dir", default="ant_walker_run", help="run directory (checkpoints, logs, exports)")
    parser.add_argument("--total-timesteps", type=int, default=None, help="override the config's total_timesteps")
    parser.add_argument("--export", action="store_true", help="export the latest checkpoint's actor and exit")
    parser.add_argument("--out", default=None, help="with --export: output file (default sb3_mo2/ant/weights/)")
    parser.add_argument("--no-progress", action="store_true", help="no tqdm bar")
    args = parser.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    if args.export:
        print(export_latest(args.run_dir, args.out))
        return
    train(args.config, args.run_dir, total_timesteps=args.total_timesteps, progress_bar=not args.no_progress)


if __name__ == "__main__":
    main()
