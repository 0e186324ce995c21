"""Replay buffers: schema, mixing, persistence, and use by the dynamics trainer."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from tissuerl.data import TRANSITION_KEYS, MixedReplayBuffer, make_buffer, to_transitions
from tissuerl.models import DynamicsTrainer, TissueDynamics


def transitions(n: int, mark: float, p: int = 4, a: int = 2) -> TensorDict:
    """``n`` transitions whose ``action`` carries ``mark`` (to tell the buffers apart)."""
    g = torch.Generator().manual_seed(int(mark * 10) + n)
    tissue = torch.rand(n, p, 2, generator=g) * 300
    robot = torch.rand(n, a, 2, generator=g) * 300
    action = torch.full((n, a, 2), float(mark))
    moved = tissue + 0.1 * action.mean(1, keepdim=True)
    nxt = TensorDict(tissue_px=moved, robot_px=robot + action, batch_size=[n])
    return TensorDict(tissue_px=tissue, robot_px=robot, action=action, next=nxt, batch_size=[n])


def test_to_transitions_selects_schema_float32_and_flattens():
    td = transitions(6, 1.0).reshape(2, 3).to(torch.float64)
    td["reward"] = torch.zeros(2, 3, 1)
    out = to_transitions(td)
    assert out.batch_size == torch.Size([6])
    assert set(out.keys(include_nested=True, leaves_only=True)) == set(TRANSITION_KEYS)
    assert all(v.dtype == torch.float32 for v in out.values(include_nested=True, leaves_only=True))
    with pytest.raises(KeyError, match="missing"):
        to_transitions(td.exclude("action"))


@pytest.mark.parametrize("fraction", [0.25, 0.5, 1.0])
def test_fixed_mix_draws_that_share_from_the_demonstrations(fraction):
    demos, explore = make_buffer(100, seed=0), make_buffer(100, seed=1)
    rb = MixedReplayBuffer(demos, explore, demo_fraction=fraction)
    rb.extend_demos(transitions(20, 1.0))
    rb.extend(transitions(80, -1.0))
    batch = rb.sample(200)
    share = (batch["action"][:, 0, 0] > 0).float().mean()
    assert share == pytest.approx(fraction)
    assert len(rb) == 100 and len(rb.demos) == 20 and len(rb.explore) == 80


def test_default_mix_is_uniform_over_the_union():
    rb = MixedReplayBuffer(make_buffer(1000, seed=0), make_buffer(1000, seed=1), seed=3)
    rb.extend_demos(transitions(100, 1.0))
    rb.extend(transitions(300, -1.0))
    shares = [(rb.sample(200)["action"][:, 0, 0] > 0).float().mean() for _ in range(50)]
    assert float(torch.stack(shares).mean()) == pytest.approx(0.25, abs=0.02)


def test_one_empty_buffer_samples_the_other_and_both_empty_raises():
    rb = MixedReplayBuffer(make_buffer(100, seed=0), make_buffer(100, seed=1), demo_fraction=0.5)
    with pytest.raises(ValueError, match="empty"):
        rb.sample(4)
    rb.extend(transitions(10, -1.0))
    assert bool((rb.sample(50)["action"] < 0).all())


def test_state_dict_round_trip_continues_identical_sampling():
    rb = MixedReplayBuffer(make_buffer(100, seed=0), make_buffer(100, seed=1), seed=2)
    rb.extend_demos(transitions(30, 1.0))
    rb.extend(transitions(40, -1.0))
    rb.sample(10)
    state = rb.state_dict()
    other = MixedReplayBuffer(make_buffer(100, seed=9), make_buffer(100, seed=8), seed=7)
    other.load_state_dict(state)
    assert (other.contents() == rb.contents()).all()
    for _ in range(3):
        assert (other.sample(25) == rb.sample(25)).all()


def test_save_and_load_on_disk(tmp_path):
    rb = MixedReplayBuffer(make_buffer(100, seed=0), make_buffer(100, seed=1), demo_fraction=0.3)
    rb.extend_demos(transitions(12, 1.0))
    rb.extend(transitions(7, -1.0))
    rb.save(tmp_path / "buffers")
    back = MixedReplayBuffer.load(tmp_path / "buffers", capacity=100, seed=0)
    assert len(back.demos) == 12 and len(back.explore) == 7 and back.demo_fraction == 0.3
    assert (back.contents() == rb.contents()).all()
    with pytest.raises(FileNotFoundError, match="mix.pt"):
        MixedReplayBuffer.load(tmp_path / "nothing")


def test_memmap_storage(tmp_path):
    rb = make_buffer(50, seed=0, memmap_dir=tmp_path / "mm")
    rb.extend(to_transitions(transitions(10, 2.0)))
    assert len(rb) == 10 and rb.sample(4)["action"].eq(2.0).all()
    assert any((tmp_path / "mm").rglob("*.memmap"))


def test_dynamics_trainer_learns_from_the_mixed_buffer():
    rb = MixedReplayBuffer(make_buffer(2000, seed=0), make_buffer(2000, seed=1), seed=2)
    rb.extend_demos(transitions(500, 1.0))
    rb.extend(transitions(500, -1.0))
    trainer = DynamicsTrainer(TissueDynamics(seed=0), rb)
    losses = trainer.train(150)
    assert bool(trainer.model.input_norm.fitted)
    assert sum(losses[-20:]) < 0.5 * sum(losses[:20])
