"""diagnosis.stacking: the members of a seed ensemble as one network compute, learn and are
tuned as each does alone (up to rounding); what cannot be stacked is refused."""

import copy
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import ConcatDataset

from diagnosis.config import TrainConfig
from diagnosis.data import WindowDataset, split
from diagnosis.distributed import World
from diagnosis.finetune import Relabelled, finetune_networks
from diagnosis.fitting import fit_network, fit_networks
from diagnosis.models import ENSEMBLE, build_model
from diagnosis.stacking import Stacked, unstacked

from .conftest import WINDOW
from .test_training import quiet

pytestmark = pytest.mark.usefixtures("one_torch_thread")

CONFIG = {"in_channels": 2, "n_classes": 3, "input_length": 512}


def members(name: str, count: int = 3) -> list[nn.Module]:
    return [build_model(name, CONFIG, seed=seed) for seed in range(count)]


@pytest.mark.parametrize("name", ["wdcnn", "resnet1d"])
def test_a_stacked_network_computes_each_member_on_its_own_windows(name):
    models = members(name)
    stacked = Stacked(models)
    assert not stacked.training or all(m.training for m in models)
    windows = [torch.randn(6, 2, 512) for _ in models]
    for mode in (True, False):  # batch statistics, then running ones
        stacked.train(mode)
        for model in models:
            model.train(mode)
        with torch.no_grad():
            alone = torch.stack([m(x) for m, x in zip(models, windows, strict=True)], dim=1)
            together = stacked(stacked.inputs(windows))
        assert together.shape == (6, 3, 3)
        torch.testing.assert_close(together, alone, rtol=1e-5, atol=1e-5)
    # in training mode each member's batch norm kept its own windows' statistics
    for k, model in enumerate(models):
        for key, value in stacked.member_state(k).items():
            torch.testing.assert_close(value, model.state_dict()[key], rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # one set of windows read by every member
        shared = stacked(windows[0])
        torch.testing.assert_close(shared[:, 1], models[1](windows[0]), rtol=1e-5, atol=1e-5)


@pytest.fixture
def float64():
    """Double precision: rounding, which Adam's normalized first steps amplify, then stays
    far below what a mixed-up member would change, so the equivalence is tested to 1e-9."""
    dtype = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(dtype)


class Double(torch.utils.data.Dataset):
    """The items of `windows` in float64."""

    def __init__(self, windows):
        self.windows = windows

    def __len__(self):
        return len(self.windows)

    def __getitem__(self, index):
        x, y = self.windows[index]
        return x.double(), y


@pytest.fixture(scope="module")
def windows(train_file):
    train, val = split(train_file, test_fraction=0.3, seed=0)
    options = {"window": WINDOW, "representation": "order"}
    train_set, val_set = (WindowDataset(train_file, samples=s, **options) for s in (train, val))
    return Double(train_set), Double(val_set), train_set.item_shape


def neural_meta(item_shape) -> dict:
    channels, length = item_shape
    config = {"in_channels": channels, "n_classes": 3, "input_length": length}
    return {"model": {"name": "resnet1d", "config": build_model("resnet1d", config).config}}


def close(mine: nn.Module, theirs: nn.Module) -> None:
    for key, value in theirs.state_dict().items():
        torch.testing.assert_close(mine.state_dict()[key], value, rtol=1e-9, atol=1e-12)


def test_the_sum_of_the_members_losses_is_each_member_s_own_adam_training(float64):
    models = members("resnet1d", 2)
    alone = [copy.deepcopy(m).train() for m in models]
    stacked = Stacked(models).train()
    together = torch.optim.Adam(stacked.parameters(), lr=1e-3)
    optimizers = [torch.optim.Adam(m.parameters(), lr=1e-3) for m in alone]
    generator = torch.Generator().manual_seed(0)
    for _ in range(5):
        windows = [torch.randn(8, 2, 512, generator=generator) for _ in models]
        labels = [torch.randint(0, 3, (8,), generator=generator) for _ in models]
        for model, optimizer, x, y in zip(alone, optimizers, windows, labels, strict=True):
            optimizer.zero_grad()
            nn.functional.cross_entropy(model(x), y).backward()
            optimizer.step()
        together.zero_grad()
        logits = stacked(stacked.inputs(windows))
        sum(nn.functional.cross_entropy(logits[:, k], y) for k, y in enumerate(labels)).backward()
        together.step()
    initial = members("resnet1d", 2)
    for start, model, mine in zip(initial, alone, unstacked(stacked, models), strict=True):
        assert (start.head.weight - model.head.weight).abs().max() > 1e-3  # it did learn
        close(mine, model)


def test_members_trained_at_once_get_what_each_gets_trained_alone(windows, float64):
    train_set, val_set, item_shape = windows
    config = TrainConfig(model="resnet1d", epochs=2, batch_size=16, patience=1, seed=3)
    configs = [config, replace(config, seed=4)]
    meta, lines = neural_meta(item_shape), []
    together = fit_networks(meta, train_set, val_set, configs, World(), "cpu", lines.append)
    for member, (model, history, best_epoch) in zip(configs, together, strict=True):
        alone = fit_network(meta, train_set, val_set, member, World(), "cpu", quiet)
        assert [entry["val_loss"] for entry in history] == pytest.approx(
            [entry["val_loss"] for entry in alone[1]], rel=1e-9
        )
        assert best_epoch == alone[2]
        close(model, alone[0])
    assert any(line.startswith("member 2: epoch 1/2") for line in lines)
    assert not torch.equal(together[0][0].head.weight, together[1][0].head.weight)
    with pytest.raises(ValueError, match="by the cross-entropy, in one process"):
        fit_networks(meta, train_set, val_set, configs, World(), "cpu", quiet, nn.Identity())


def test_members_tuned_at_once_get_what_each_gets_tuned_alone(windows, float64):
    train_set, _, item_shape = windows
    meta = neural_meta(item_shape)["model"]
    models = [build_model(meta["name"], meta["config"], seed=seed).eval() for seed in (0, 1)]
    labelled = ConcatDataset([Relabelled(train_set, np.arange(0, 12, 3), np.arange(4) % 3)])
    configs = [TrainConfig(batch_size=8, seed=seed) for seed in (0, 1)]
    options = {"source_weight": 0.5}
    together = finetune_networks(
        [copy.deepcopy(m) for m in models],
        [labelled] * 2,
        train_set,
        configs,
        1e-3,
        6,
        "cpu",
        quiet,
        **options,
    )
    for model, member, (tuned, history) in zip(models, configs, together, strict=True):
        ((alone, alone_history),) = finetune_networks(
            [copy.deepcopy(model)],
            [labelled],
            train_set,
            [member],
            1e-3,
            6,
            "cpu",
            quiet,
            **options,
        )
        for key in ("target_loss", "source_loss"):
            assert [h[key] for h in history] == pytest.approx(
                [h[key] for h in alone_history], rel=1e-9
            )
        close(tuned, alone)
        assert not torch.equal(tuned.head.weight, model.head.weight)


def test_an_ensemble_of_one_architecture_predicts_stacked_as_its_members_do():
    models = members("resnet1d", 2)
    ensemble = build_model(
        ENSEMBLE, {"members": [{"name": "resnet1d", "config": m.config} for m in models]}
    )
    for target, model in zip(ensemble.members, models, strict=True):
        target.load_state_dict(model.state_dict())
    x = torch.randn(5, 2, 512)

    def mean_of(models):
        return torch.stack([torch.softmax(m.eval()(x), dim=1) for m in models]).mean(dim=0)

    with torch.no_grad():
        torch.testing.assert_close(torch.softmax(ensemble.eval()(x), dim=1), mean_of(models))
        stacked = ensemble._stacked_members()
        ensemble(x)
        assert ensemble._stacked_members() is stacked  # built once, not per batch
        other = members("resnet1d", 3)[2]  # new weights: the stacked copy follows them
        ensemble.members[0].load_state_dict(other.state_dict())
        torch.testing.assert_close(torch.softmax(ensemble(x), dim=1), mean_of([other, models[1]]))
    ensemble.train()  # in training mode the members' own layers run (their statistics move)
    before = ensemble.members[0].body[1].running_mean.clone()
    with torch.no_grad():
        ensemble(x)
    assert not torch.equal(ensemble.members[0].body[1].running_mean, before)


def test_what_cannot_be_stacked_is_refused():
    with pytest.raises(ValueError, match="at least 2 models, got 1"):
        Stacked(members("wdcnn", 1))
    wide = build_model("wdcnn", {**CONFIG, "width": 0.5}, seed=0)
    with pytest.raises(ValueError, match="differ in their layers"):
        Stacked([members("wdcnn", 1)[0], wide])
    with pytest.raises(ValueError, match="differ in their layers"):
        Stacked([members("wdcnn", 1)[0], members("resnet1d", 1)[0]])
    odd = members("wdcnn", 2)
    for model in odd:
        model.body[2] = nn.Dropout(0.1)
    with pytest.raises(ValueError, match="a Dropout layer cannot be stacked"):
        Stacked(odd)
