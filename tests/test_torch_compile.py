"""``torch_compile=True``: the compiled option networks give the eager losses and gradients, a compiled run resumes
exactly, and a compiler failure falls back to the eager step without changing what is learnt."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import TINY_TRAINER

from sb3_mo2.offline import compiled
from sb3_mo2.offline.compiled import compile_option_networks, uncompile
from sb3_mo2.offline.heading import heading_labels
from sb3_mo2.offline.objectives import compute_losses
from sb3_mo2.offline.settings import TrainerSettings
from sb3_mo2.offline.trainer import MO2, OfflineOptionTrainer
from sb3_mo2.options.policy import OptionPolicy
from sb3_mo2.options.transition_model import TransitionModel

D, A, M = 29, 8, 4
TINY = dict(TINY_TRAINER)


def ant_networks(torso: str) -> tuple[OptionPolicy, TransitionModel]:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    policy = OptionPolicy(
        D,
        A,
        [-1.0] * A,
        [1.0] * A,
        num_options=M,
        net_arch=(16, 16),
        controller_component_size=8,
        state_mean=rng.normal(size=D),
        state_std=rng.uniform(0.5, 1.5, size=D),
        state_layout="ant",
        low_level_torso=torso,
        low_level_std="fixed" if torso == "heading_frame" else "learned",
        low_level_net_arch=(24, 24),
    )
    return policy, TransitionModel(D, A, M, net_arch=(16, 16))


def losses_and_gradients(policy: OptionPolicy, model: TransitionModel, states, actions, starts, labels, pred_fraction=1.0):
    policy.zero_grad(set_to_none=True)
    model.zero_grad(set_to_none=True)
    out = compute_losses(
        policy,
        model,
        states,
        actions,
        starts,
        alpha=0.5,
        m=model.max_log_prob,
        generator=torch.Generator().manual_seed(3),
        heading_labels=labels,
        heading_weight=1.0,
        heading_controller_weight=1.0,
        heading_termination_weight=1.0,
        pred_fraction=pred_fraction,
    )
    (out.options_loss + out.transition_loss).backward()
    grads = {name: p.grad.clone() for name, p in [*policy.named_parameters(), *model.named_parameters()] if p.grad is not None}
    return out, grads


def test_compiled_networks_give_the_eager_losses_and_gradients():
    # float64, so that the comparison sees the math and not float32's rounding (which, with the fixed std 0.1,
    # reaches 1e-5 of the largest gradients); the heading setting, the one the compile is for. p~T's pass is compiled
    # with dynamic shapes: O_pred on all (b, t) and on a share of them (pred_fraction, a different row count) run
    # through the same compiled pass
    rng = np.random.default_rng(1)
    states = torch.as_tensor(rng.normal(size=(3, 12, D)), dtype=torch.float64)
    states[..., 3:7] /= states[..., 3:7].norm(dim=-1, keepdim=True)  # unit torso quaternions
    actions = torch.rand(3, 12, A, generator=torch.Generator().manual_seed(2), dtype=torch.float64) * 2 - 1
    starts = torch.tensor([True, False, True])
    labels = heading_labels(states[..., :2], 4, M)
    policy, model = ant_networks("heading_frame")
    policy, model = policy.double(), model.double()
    fractions = (1.0, 0.25)
    eager = [losses_and_gradients(policy, model, states, actions, starts, labels, f) for f in fractions]
    modules = compile_option_networks(policy, model)
    assert compiled.COMPILED_TRANSITION_METHOD in vars(model)
    try:
        fast = [losses_and_gradients(policy, model, states, actions, starts, labels, f) for f in fractions]
    finally:
        uncompile(modules)
    assert compiled.COMPILED_TRANSITION_METHOD not in vars(model)
    for (fast_out, fast_grads), (eager_out, eager_grads) in zip(fast, eager):
        for name in ("options_loss", "transition_loss"):
            torch.testing.assert_close(getattr(fast_out, name), getattr(eager_out, name), rtol=1e-5, atol=1e-5)
        assert fast_out.stats.keys() == eager_out.stats.keys()
        for key, value in eager_out.stats.items():
            assert fast_out.stats[key] == pytest.approx(value, rel=1e-5, abs=1e-5), key
        assert fast_grads.keys() == eager_grads.keys() and len(eager_grads) > 10
        assert any(name.startswith("net.") for name in eager_grads)  # p~T's parameters are compared too
        for name, grad in eager_grads.items():
            torch.testing.assert_close(fast_grads[name], grad, rtol=1e-5, atol=1e-5, msg=name)
    # undone: the networks run eagerly again, bit for bit
    again, _ = losses_and_gradients(policy, model, states, actions, starts, labels)
    assert again.options_loss.item() == eager[0][0].options_loss.item()


def test_compiled_trainer_resumes_exactly_and_stores_the_setting(pointmaze_dataset_id, tmp_path):
    kwargs = dict(TINY, checkpoint_interval=2, checkpoint_dir=str(tmp_path / "ckpt"), seed=2, torch_compile=True)
    trainer = MO2(pointmaze_dataset_id, alpha=0.5, **kwargs)
    trainer.learn(4, progress_bar=False)
    assert trainer.compile_seconds is not None and trainer.compile_seconds > 0
    assert trainer.config()["torch_compile"] is True
    resumed = OfflineOptionTrainer.resume(tmp_path / "ckpt" / "mo2_checkpoint_2_steps.pt", checkpoint_interval=None)
    assert resumed.torch_compile and resumed.num_steps == 2
    resumed.learn(4, progress_bar=False)
    for a, b in zip(trainer.options.state_dict().values(), resumed.options.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    # saved options carry the trained weights, not a compiled wrapper: they load and run anywhere
    loaded = OptionPolicy.load(trainer.save_options(tmp_path / "options.pt"))
    assert loaded.state_dict().keys() == trainer.options.state_dict().keys()


def test_a_compiler_failure_falls_back_to_the_eager_step(pointmaze_dataset_id, monkeypatch):
    eager = MO2(pointmaze_dataset_id, alpha=0.5, **TINY, seed=4)
    eager.learn(3, progress_bar=False)

    def broken_compile(options, transition_model=None):
        modules = [getattr(options, name) for name in compiled.COMPILED_NETWORKS]

        def fail(*args, **kwargs):
            raise RuntimeError("no C++ compiler on this machine")

        for module in modules:
            module._compiled_call_impl = fail
        return modules

    monkeypatch.setattr("sb3_mo2.offline.trainer.compile_option_networks", broken_compile)
    trainer = MO2(pointmaze_dataset_id, alpha=0.5, **TINY, seed=4, torch_compile=True)
    with pytest.warns(UserWarning, match="the first compiled step failed .*no C\\+\\+ compiler.*training eagerly"):
        trainer.learn(3, progress_bar=False)
    assert trainer.compile_seconds is None
    # the retried step drew what the failed one drew: the run is the eager run
    for a, b in zip(eager.options.state_dict().values(), trainer.options.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_the_setting_is_checked_and_stored_only_when_on():
    with pytest.raises(ValueError, match="torch_compile must be True or False, got 'yes'"):
        TrainerSettings(torch_compile="yes")
    assert "torch_compile" not in TrainerSettings().resolved().to_config()
    assert TrainerSettings(torch_compile=True).resolved().to_config()["torch_compile"] is True
