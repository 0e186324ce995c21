from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tissuerl.models import DynamicsTrainer, TissueDynamics, TissueDynamicsEnsemble, r2_score


def _transitions(n: int, seed: int, num_points: int = 4, num_arms: int = 2) -> TensorDict:
    """Synthetic transitions whose velocity is a smooth function of state and input."""
    g = torch.Generator().manual_seed(seed)
    tissue = torch.rand(n, num_points, 2, generator=g) * 200 + 150
    robot = torch.rand(n, num_arms, 2, generator=g) * 200 + 150
    action = (torch.randint(-1, 2, (n, num_arms, 2), generator=g) * 5).float()
    mix = torch.randn(num_points * 2, num_arms * 2, generator=g) * 0.3
    vel = action.reshape(n, -1) @ mix.T
    vel = vel * (1 + 0.002 * (tissue.reshape(n, -1) - 250))  # state-dependent gain
    nxt = TensorDict(
        tissue_px=tissue + vel.reshape(n, num_points, 2), robot_px=robot + action, batch_size=[n]
    )
    return TensorDict(tissue_px=tissue, robot_px=robot, action=action, next=nxt, batch_size=[n])


def test_shapes_keys_and_paper_defaults():
    model = TissueDynamics(num_points=4, num_arms=2, seed=0)
    linears = model.linear_layers()
    assert [(m.in_features, m.out_features) for m in linears] == [(16, 12), (12, 12), (12, 8)]
    assert isinstance(model.net[1], torch.nn.ReLU)
    td = _transitions(5, 0).exclude("next")
    out = model(td)
    assert out["next", "tissue_px"].shape == (5, 4, 2)
    other = TissueDynamics(num_points=3, num_arms=1, hidden_sizes=(7,), seed=0)
    assert other.linear_layers()[0].in_features == 3 * 2 + 4
    root = TissueDynamics(seed=0, out_key="tissue_px")
    assert root.out_keys == ["tissue_px"]


def test_seeded_init_is_normal_and_repeatable():
    a, b = TissueDynamics(seed=1), TissueDynamics(seed=1)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    assert not torch.equal(TissueDynamics(seed=2).net[0].weight, a.net[0].weight)
    w = TissueDynamics(seed=0, hidden_sizes=(2000,), init_std=0.5).net[0].weight
    assert w.std().item() == pytest.approx(0.5, rel=0.05)
    assert w.mean().abs().item() < 0.02


def test_fused_layers_equal_velocity_with_normalisation():
    model = TissueDynamics(seed=0)
    data = _transitions(300, 1)
    feats = model.features(data["tissue_px"], data["robot_px"], data["action"])
    model.fit_normalization(feats, data["next", "tissue_px"] - data["tissue_px"])
    weights, biases, act = model.fused_layers()
    x = feats[:20]
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        x = x @ w.T + b
        if i < len(weights) - 1:
            x = torch.relu(x)
    expected = model.velocity(data["tissue_px"][:20], data["robot_px"][:20], data["action"][:20])
    torch.testing.assert_close(x.view(20, 4, 2), expected, rtol=1e-4, atol=1e-4)


def test_normalisation_is_saved_with_state_dict():
    model = TissueDynamics(seed=0)
    model.fit_normalization(torch.randn(50, 16) * 10 + 3, torch.randn(50, 8))
    clone = TissueDynamics(seed=5)
    clone.load_state_dict(model.state_dict())
    x = (torch.rand(3, 4, 2), torch.rand(3, 2, 2), torch.rand(3, 2, 2))
    torch.testing.assert_close(clone.velocity(*x), model.velocity(*x))
    assert bool(clone.input_norm.fitted)


def test_min_input_scale_floors_the_fitted_scales_of_positions_and_actions():
    """``min_input_scale=(positions, action)``: a feature narrower in the data than its floor
    gets the floor, a wider one keeps its spread; the locations are the data's either way."""
    from tissuerl.frames import CAMERA

    model = TissueDynamics(4, 2, seed=0, frame=CAMERA, min_input_scale=(3.0, 1.0))
    feats = torch.randn(400, 24) * 0.2 + 5.0  # 12 tissue, 6 robot, 6 action coordinates
    feats[:, 0] = torch.randn(400) * 8.0 + 5.0  # a tissue coordinate spread wider than 3 mm
    model.fit_normalization(feats, torch.randn(400, 12))
    scale = model.input_norm.scale
    assert scale[0] == pytest.approx(8.0, rel=0.15)
    assert torch.all(scale[1:18] == 3.0) and torch.all(scale[18:] == 1.0)
    torch.testing.assert_close(model.input_norm.loc, feats.mean(0))
    plain = TissueDynamics(4, 2, seed=0, frame=CAMERA)
    plain.fit_normalization(feats, torch.randn(400, 12))
    assert plain.input_norm.scale[1] == pytest.approx(0.2, rel=0.2)
    with pytest.raises(ValueError, match="min_input_scale"):
        TissueDynamics(seed=0, min_input_scale=(-1.0, 0.0))


def test_the_camera_frame_models_floor_their_input_scales_and_the_image_frame_does_not():
    """The builders give the camera frame's model (and every ensemble member) the floors of
    ``DEFAULT_MIN_INPUT_SCALE``; the paper's image-frame model fits its scales alone."""
    from tissuerl.frames import CAMERA
    from tissuerl.training.builders import DEFAULT_MIN_INPUT_SCALE, make_learner_parts

    model, _ = make_learner_parts(4, 2, seed=0, frame=CAMERA)
    assert model.min_input_scale == DEFAULT_MIN_INPUT_SCALE["camera"] == (3.0, 1.0)
    ensemble, _ = make_learner_parts(4, 2, seed=0, frame=CAMERA, members=2)
    assert all(m.min_input_scale == (3.0, 1.0) for m in ensemble.members)
    assert make_learner_parts(4, 2, seed=0)[0].min_input_scale is None


def test_trainer_learns_and_generalises():
    data = _transitions(3000, 2)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(3000), generator=torch.Generator().manual_seed(0)
    )
    rb.extend(data[:2500])
    model = TissueDynamics(seed=0)
    trainer = DynamicsTrainer(model, rb)
    assert trainer.batch_size == 200
    assert trainer.optimizer.param_groups[0]["lr"] == 0.01
    losses = trainer.train(800)
    assert sum(losses[-50:]) / 50 < 0.2 * sum(losses[:10]) / 10
    held = data[2500:]
    pred = model.velocity(held["tissue_px"], held["robot_px"], held["action"])
    assert r2_score(pred.detach(), held["next", "tissue_px"] - held["tissue_px"]) > 0.95


def _affine_member(member: TissueDynamics, gain: torch.Tensor, drift: torch.Tensor) -> None:
    """Makes a member without hidden layers the known map ``velocity = gain @ action + drift``."""
    with torch.no_grad():
        weight = torch.zeros(8, 16)
        weight[:, 12:] = gain  # action columns; tissue and robot positions have no effect
        member.net[0].weight.copy_(weight)
        member.net[0].bias.copy_(drift)


def test_ensemble_of_known_members_has_their_mean_and_sample_spread():
    """Two members with known gains: mean and spread are the hand-computed values.

    A wrong mean sends the planners after a model nobody trained; a wrong spread (a variance,
    a population std, another axis) misreports how much the members disagree, which is what
    users read as the model's uncertainty. The spread is the sample standard deviation over
    members (``torch.std``'s default), so two members ``a``, ``b`` give ``|a - b| / sqrt(2)``.
    """
    ens = TissueDynamicsEnsemble(num_models=2, hidden_sizes=(), seed=0)
    gain = torch.zeros(8, 4)
    gain[0, 0] = 1.0  # tissue point 0's u follows wrist 0's u
    drift = torch.zeros(8)
    drift[1] = 2.0
    _affine_member(ens.members[0], gain, drift)
    _affine_member(ens.members[1], 3.0 * gain, -drift)
    tissue, robot = torch.full((1, 4, 2), 250.0), torch.full((1, 2, 2), 200.0)
    action = torch.tensor([[[4.0, 0.0], [0.0, 0.0]]])
    mean, std = ens.velocity_stats(tissue, robot, action)
    # member 0: point 0 moves (4, 2); member 1: (12, -2); every other coordinate is 0
    expected_mean = torch.zeros(1, 4, 2)
    expected_mean[0, 0] = torch.tensor([8.0, 0.0])
    expected_std = torch.zeros(1, 4, 2)
    expected_std[0, 0] = torch.tensor([8.0, 4.0]) / 2**0.5
    torch.testing.assert_close(mean, expected_mean)
    torch.testing.assert_close(std, expected_std)
    torch.testing.assert_close(ens.velocity(tissue, robot, action), expected_mean)
    td = TensorDict(tissue_px=tissue, robot_px=robot, action=action, batch_size=[1])
    out = ens(td)
    torch.testing.assert_close(out["next", "tissue_px"], tissue + expected_mean)
    torch.testing.assert_close(out["next", "tissue_px_std"], expected_std)
    # No hidden layer: the fused mean of affine maps is the affine map of the mean gains.
    weights, biases, _ = ens.fused_layers()
    assert len(weights) == 1
    torch.testing.assert_close(weights[0][:, 12:], 2.0 * gain)
    torch.testing.assert_close(biases[0], torch.zeros(8))


def test_identical_members_agree_exactly_and_fuse_to_one_member():
    """K copies of one trained model: the ensemble is that model, with zero spread.

    Checks the fused block-diagonal layers (what the planners' fast path runs) against a
    single member rather than against a re-derivation of the ensemble mean: a misplaced block
    or a wrong output average makes the fast path plan with a different model than
    ``velocity``.
    """
    data = _transitions(400, 3)
    single = TissueDynamics(seed=0)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(400), generator=torch.Generator().manual_seed(1)
    )
    rb.extend(data)
    DynamicsTrainer(single, rb).train(30)  # normalisers fitted, weights trained
    ens = TissueDynamicsEnsemble(num_models=3, seed=5)
    for member in ens.members:
        member.load_state_dict(single.state_dict())
    x = (data["tissue_px"][:10], data["robot_px"][:10], data["action"][:10])
    mean, std = ens.velocity_stats(*x)
    expected = single.velocity(*x).detach()
    torch.testing.assert_close(mean.detach(), expected, rtol=1e-5, atol=1e-5)
    assert torch.equal(std, torch.zeros_like(std))
    weights, biases, _ = ens.fused_layers()
    assert [w.shape for w in weights] == [(36, 16), (36, 36), (8, 36)]  # 3 members side by side
    h = single.features(*x)
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = h @ w.T + b
        if i < len(weights) - 1:
            h = torch.relu(h)
    torch.testing.assert_close(h.view(10, 4, 2), expected, rtol=1e-4, atol=1e-4)


def test_trained_members_disagree_and_the_fused_layers_match_velocity():
    """Members initialised and trained apart disagree somewhere; fusing keeps their mean."""
    ens = TissueDynamicsEnsemble(num_models=3, seed=0)
    data = _transitions(400, 3)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(400), generator=torch.Generator().manual_seed(1)
    )
    rb.extend(data)
    DynamicsTrainer(ens, rb).train(50)
    x = (data["tissue_px"][:10], data["robot_px"][:10], data["action"][:10])
    mean, std = ens.velocity_stats(*x)
    assert (std > 0).all()
    weights, biases, _ = ens.fused_layers()
    h = ens.members[0].features(*x)
    for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
        h = h @ w.T + b
        if i < len(weights) - 1:
            h = torch.relu(h)
    torch.testing.assert_close(h.view(10, 4, 2), mean.detach(), rtol=1e-4, atol=1e-4)
    out = ens(data[:4].exclude("next"))
    assert out["next", "tissue_px_std"].shape == (4, 4, 2)


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_model_and_trainer_on_cuda():
    data = _transitions(500, 4)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(500, device="cuda"))
    rb.extend(data.to("cuda"))
    model = TissueDynamics(seed=0, device="cuda")
    DynamicsTrainer(model, rb).train(20)
    assert model.velocity(
        *(data[:3].to("cuda")[k] for k in ("tissue_px", "robot_px", "action"))
    ).is_cuda


def test_trainer_can_use_measured_wrist_motion():
    data = _transitions(600, 5)
    # Commands that differ from the wrist motion (as where the env clips): features use the motion.
    data["action"][:300] = data["action"][:300] * 3
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(600), generator=torch.Generator().manual_seed(0)
    )
    rb.extend(data)
    trainer = DynamicsTrainer(TissueDynamics(seed=0), rb, robot_input="measured")
    feats = trainer.features(trainer.model, data[:2])
    torch.testing.assert_close(
        feats[:, -4:], (data["next", "robot_px"] - data["robot_px"])[:2].reshape(2, 4)
    )
    with pytest.raises(ValueError):
        DynamicsTrainer(TissueDynamics(seed=0), rb, robot_input="commanded")
