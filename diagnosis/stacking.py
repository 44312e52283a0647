"""The members of a seed ensemble trained as one network.

A seed ensemble's members (`diagnosis.models.Ensemble`) share an architecture and differ in
their initial weights and in the order they see the windows. Trained one after another, three
members cost three times one. The models here are small (an order spectrum of a few hundred
points per window), so a training step spends much of its time on what every layer costs
whatever its width; one pass of a network K times as wide, its convolutions grouped, costs
far less than K passes of the narrow one (docs/experiments.md, "the ensemble as one network").

`Stacked(models)` is that network: every convolution K times as wide and grouped K times more
(member k's channels are block k of every layer), every batch norm K times as wide (a
channel's statistics are its member's, over its member's windows), every linear layer K
separate ones (`GroupedLinear`), the layers without weights as they are (they act on each
channel alone). Its input is the K members' windows side by side along the channels, member k's
block k (or one set of windows [N, C, L] that every member reads); its output the K members'
logits [N, K, n_classes]. Nothing crosses between blocks, so
the sum of the members' losses gives each member's weights the gradient it gets alone, and
Adam's step is elementwise: training the stacked network on each member's own batches is
training the members one after another, up to rounding (a grouped convolution sums in another
order). `Stacked.member_state` gives member k's state_dict back, for its own model
(`unstacked`). In eval mode the stacked network is also the members' faster inference
(`diagnosis.models.Ensemble`, the adaptation of their batch-norm statistics).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

CHANNELWISE = (nn.ReLU, nn.MaxPool1d, nn.AdaptiveAvgPool1d, nn.Flatten, nn.Identity)
"""Layers without weights that act on each channel alone: the same in the stacked network."""


class GroupedLinear(nn.Module):
    """K linear layers of the same shape side by side: [N, K * in] -> [N, K * out], block k of
    the output member k's layer of block k of the input (weight [K, out, in], bias [K, out])."""

    def __init__(self, layers: list[nn.Linear]):
        super().__init__()
        self.groups = len(layers)
        self.weight = nn.Parameter(torch.stack([layer.weight.detach() for layer in layers]))
        self.bias = (
            None
            if layers[0].bias is None
            else nn.Parameter(torch.stack([layer.bias.detach() for layer in layers]))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        blocks = x.view(x.shape[0], self.groups, -1)
        out = torch.einsum("nki,koi->nko", blocks, self.weight)
        if self.bias is not None:
            out = out + self.bias
        return out.reshape(x.shape[0], -1)


def _stacked_layer(layers: list[nn.Module]) -> nn.Module:
    """One layer of the stacked network from the members' layers `layers` (module docstring).
    Raises ValueError for a layer that cannot be stacked."""
    first, k = layers[0], len(layers)
    if isinstance(first, nn.Conv1d):
        stacked = nn.Conv1d(
            k * first.in_channels,
            k * first.out_channels,
            first.kernel_size,
            stride=first.stride,
            padding=first.padding,
            dilation=first.dilation,
            groups=k * first.groups,
            bias=first.bias is not None,
            padding_mode=first.padding_mode,
        )
    elif isinstance(first, nn.BatchNorm1d):
        stacked = nn.BatchNorm1d(
            k * first.num_features,
            eps=first.eps,
            momentum=first.momentum,
            affine=first.affine,
            track_running_stats=first.track_running_stats,
        )
    elif isinstance(first, nn.Linear):
        return GroupedLinear(layers)
    elif isinstance(first, CHANNELWISE):
        return copy.deepcopy(first)
    else:
        raise ValueError(f"a {type(first).__name__} layer cannot be stacked")
    states = [layer.state_dict() for layer in layers]
    stacked.load_state_dict(
        {
            name: value if value.ndim == 0 else torch.cat([state[name] for state in states])
            for name, value in states[0].items()  # num_batches_tracked: the same count
        }
    )
    return stacked


def _stacked_tree(modules: list[nn.Module]) -> nn.Module:
    """The stacked network of the members' modules `modules`, child by child."""
    children = [name for name, _ in modules[0].named_children()]
    if not children:
        return _stacked_layer(modules)
    tree = copy.copy(modules[0])  # its forward and attributes; its children replaced
    tree._modules = dict(tree._modules)
    for name in children:
        setattr(tree, name, _stacked_tree([getattr(module, name) for module in modules]))
    return tree


class Stacked(nn.Module):
    """The models `models` (the same architecture, a `body` and a `head` as
    `diagnosis.models` builds them) as one network (module docstring): input [N, K * C, L],
    member k's windows in channels k * C .. (k + 1) * C, output [N, K, n_classes]. Raises
    ValueError for fewer than two models, models of different layers or a layer it cannot
    stack."""

    def __init__(self, models: list[nn.Module]):
        super().__init__()
        if len(models) < 2:
            raise ValueError(f"stacking needs at least 2 models, got {len(models)}")
        layouts = {
            tuple((name, type(layer)) for name, layer in model.named_modules())
            + tuple((name, tuple(value.shape)) for name, value in model.state_dict().items())
            for model in models
        }
        if len(layouts) > 1:
            raise ValueError("the models to stack differ in their layers")
        self.members = len(models)
        self.in_channels = models[0].in_channels
        self.body = _stacked_tree([model.body for model in models])
        self.head = _stacked_tree([model.head for model in models])
        self.train(models[0].training)  # its new layers start in training mode

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Each member's logits [N, K, n_classes] of its windows x [N, K * C, L], or of the
        same windows x [N, C, L]."""
        if x.shape[1] == self.in_channels:
            x = x.repeat(1, self.members, 1)
        return self.head(self.body(x)).view(x.shape[0], self.members, -1)

    def inputs(self, windows: list[torch.Tensor]) -> torch.Tensor:
        """The stacked input of each member's windows [N, C, L] -> [N, K * C, L]."""
        return torch.cat(windows, dim=1)

    def member_state(self, k: int) -> dict[str, torch.Tensor]:
        """A copy of member k's present state_dict (its own model's keys)."""
        state = self.state_dict()
        member = {}
        for prefix, layer in self.named_modules():
            if any(layer.children()):
                continue
            for name, _ in layer.state_dict().items():
                key = f"{prefix}.{name}"
                value = state[key]
                if isinstance(layer, GroupedLinear):
                    member[key] = value[k].clone()
                elif value.ndim == 0:
                    member[key] = value.clone()
                else:
                    member[key] = value.chunk(self.members)[k].clone()
        return member


def unstacked(stacked: Stacked, models: list[nn.Module]) -> list[nn.Module]:
    """Copies of the members `models` with `stacked`'s weights, each in `models`' mode."""
    copies = [copy.deepcopy(model) for model in models]
    for k, model in enumerate(copies):
        model.load_state_dict(stacked.member_state(k))
    return copies
