"""Classifiers of windows, neural or classical, behind one interface.

train, evaluate, predict, benchmark and transfer use a model through `Classifier` whatever its
kind, as scikit-learn uses an estimator: made with its hyper-parameters (`meta`, the checkpoint
dict without the weights, whose ``training`` is the `TrainConfig`; where it trains and logs),
`fit(train, val)` on the windows of a training file, returning itself, `predict_proba` of the
windows of any file (as `dataset` prepares them for the model), `classes_` (the class names of
the probability columns). `diagnosis.checkpoint` saves and loads either kind.

- `NeuralClassifier`: a neural model (`diagnosis.models`) trained by
  `diagnosis.fitting.fit_network`; its probabilities are the softmax of its logits.
- `ClassicalClassifier`: a classical scikit-learn model (`diagnosis.classical`) fitted on the
  features of the training windows (`diagnosis.classical.window_features`).

`classifier_class` gives the class of a model name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from datagen.baseline import BASELINE_ATTR
from datagen.io import Dataset

from .classical import (
    CLASSICAL,
    check_classical_input,
    check_fitted,
    make_classical,
    window_features,
)
from .config import TrainConfig
from .data import WindowDataset
from .distributed import World
from .fitting import Log, fit_network, fit_networks
from .models import build_model


class Classifier(ABC):
    """A classifier of windows with what it needs to read a dataset file.

    Parameters
    ----------
    meta
        The checkpoint dict without the weights (`diagnosis.metadata.checkpoint_dict`): the
        model's name and config, class names, input and ``training``, the hyper-parameters
        `fit` trains by (`hyper_parameters`).
    model
        The fitted `nn.Module` (on the CPU, in eval mode) or scikit-learn Pipeline; None
        until `fit`.
    path
        The model file it was loaded from; None for a model not loaded from a file.
    world
        `fit`: this process's place among the torchrun processes (None: a world of one).
    device
        `fit`: where the model trains.
    log
        `fit`: where the progress lines go (None: nowhere).
    """

    kind: ClassVar[str]
    """The kind of model it is, as its checkpoint names it: "torch" or "sklearn"."""
    file_name: ClassVar[str]
    """Its model file in a run directory."""
    weights_key: ClassVar[str]
    """The key of its weights (`weights`) in its checkpoint dict."""
    distributed: ClassVar[bool]
    """Whether it trains under torchrun (distributed data parallel)."""

    def __init__(
        self,
        meta: dict,
        model: object = None,
        path: Path | None = None,
        *,
        world: World | None = None,
        device: str | torch.device = "cpu",
        log: Log | None = None,
    ):
        self.meta = meta
        self.model = model
        self.path = path
        self.world = World() if world is None else world
        self.device = torch.device(device)
        self.log = _silent if log is None else log

    @property
    def hyper_parameters(self) -> TrainConfig:
        """The hyper-parameters `fit` trains by: the checkpoint dict's ``training``."""
        return TrainConfig(**self.meta["training"])

    @property
    def name(self) -> str:
        return self.meta["model"]["name"]

    @property
    def label_names(self) -> list[str]:
        """The class names, index = probability column (the checkpoint's ``label_names``)."""
        return self.meta["label_names"]

    @property
    def classes_(self) -> np.ndarray:
        """The class name of each column of `predict_proba` (scikit-learn's convention)."""
        return np.array(self.label_names)

    @property
    def input_config(self) -> dict:
        return self.meta["input"]

    @property
    def made_from(self) -> list[dict]:
        """The records of the real samples the model was made from, each with the ``sha256``
        of their file and their ``samples`` (`diagnosis.metadata.built_on` reads them): the
        healthy-baseline records of its training files (the checkpoint's ``data``, an
        ensemble's per member)."""
        files = self.meta["data"].get("members", [self.meta["data"]])
        return [file[BASELINE_ATTR] for file in files if BASELINE_ATTR in file]

    def dataset(self, path: str | Path, samples=None, meta: Dataset | None = None) -> WindowDataset:
        """The windows of dataset file `path` as the model reads them.

        Parameters
        ----------
        path
            A dataset file.
        samples
            Its samples to read, as in `WindowDataset` (None: all).
        meta
            Its metadata, where the caller has read it (None: read here).

        Returns
        -------
        WindowDataset
            With the model's channels, window, hop, rate and representation.
        """
        return WindowDataset(path, samples=samples, meta=meta, **self.input_config)

    @classmethod
    @abstractmethod
    def model_config(cls, config: TrainConfig, dataset: WindowDataset) -> dict:
        """The checkpoint's ``model.config`` of a model trained by `config` on the windows of
        `dataset`. Raises ValueError when the model cannot read them."""

    @staticmethod  # noqa: B027 (a no-op: a neural model reads any windows)
    def check_input(dataset: WindowDataset) -> None:
        """Raise ValueError, naming the file, when `dataset` cannot feed this kind of model."""

    @property
    @abstractmethod
    def torch_threads(self) -> int | None:
        """The torch intra-op threads the fitted weights depend on (`diagnosis.threads`);
        None where the fit does not use torch."""

    @abstractmethod
    def fit(self, train: WindowDataset, val: WindowDataset | None = None) -> Classifier:
        """Fit the model of `meta` by `hyper_parameters` on the windows `train` and set `model`,
        ``history_`` (one dict per epoch, empty without epochs) and ``best_epoch_`` (None
        without epochs).

        Parameters
        ----------
        train
            The training windows.
        val
            The validation windows (a neural model's early stopping; None: none).

        Returns
        -------
        Classifier
            self.
        """

    @abstractmethod
    def predict_proba(
        self, dataset: WindowDataset, *, batch_size: int = 256, device: str | torch.device = "cpu"
    ) -> np.ndarray:
        """Class probabilities of the windows of `dataset`.

        Parameters
        ----------
        dataset
            M windows as the model reads them (`dataset`).
        batch_size
            Windows per forward pass of a neural model.
        device
            Where a neural model runs (it is back on the CPU afterwards).

        Returns
        -------
        numpy.ndarray
            [M, K] float64, rows summing to 1; column k is ``classes_[k]``.
        """

    @abstractmethod
    def weights(self) -> object:
        """What the checkpoint stores under `weights_key`."""

    @classmethod
    @abstractmethod
    def from_weights(cls, meta: dict, weights: object, path: Path) -> Classifier:
        """The classifier of checkpoint dict `meta` and its stored `weights`, read from
        `path`. Raises ValueError saying what is wrong with them."""


class NeuralClassifier(Classifier):
    """A neural model (`diagnosis.models`): `model` is the `nn.Module`."""

    kind = "torch"
    file_name = "model.pt"
    weights_key = "state_dict"
    distributed = True

    @classmethod
    def model_config(cls, config, dataset):
        """The neural model's constructor arguments for `dataset`'s items, defaults filled
        in."""
        channels, length = dataset.item_shape
        model_config = {
            "in_channels": channels,
            "n_classes": len(dataset.label_names),
            "input_length": length,
        }
        try:
            return build_model(config.model, model_config).config
        except ValueError as error:
            raise ValueError(
                f"model {config.model!r} with input {config.input!r} (window {config.window} -> "
                f"{length} points): {error}"
            ) from None

    @property
    def torch_threads(self):
        return torch.get_num_threads()

    def __init__(self, meta, model=None, path=None, *, objective: nn.Module | None = None, **fit):
        """`Classifier`'s, and `objective`: `fit`'s loss in place of the cross-entropy (domain
        adaptation; `diagnosis.fitting.fit_network`)."""
        super().__init__(meta, model, path, **fit)
        self.objective = objective

    def fit(self, train, val=None):
        """`Classifier.fit` by `diagnosis.fitting.fit_network`. Raises ValueError without
        `val`: training stops early on the validation loss."""
        if val is None:
            raise ValueError(f"{self.name}: a neural model needs validation windows (val)")
        self.model, self.history_, self.best_epoch_ = fit_network(
            self.meta,
            train,
            val,
            self.hyper_parameters,
            self.world,
            self.device,
            self.log,
            self.objective,
        )
        return self

    @classmethod
    def fit_members(
        cls, metas: list[dict], train, val, *, device="cpu", log: Log | None = None
    ) -> list[NeuralClassifier]:
        """The fitted models of checkpoint dicts `metas` (the members of a seed ensemble: the
        same but for their ``training`` seed), trained at once on `train` with early stopping
        on `val` (`diagnosis.fitting.fit_networks`), as `fit` trains each alone."""
        members = [cls(meta, device=device, log=log) for meta in metas]
        fitted = fit_networks(
            metas[0],
            train,
            val,
            [member.hyper_parameters for member in members],
            members[0].world,
            members[0].device,
            members[0].log,
        )
        for member, (model, history, best_epoch) in zip(members, fitted, strict=True):
            member.model, member.history_, member.best_epoch_ = model, history, best_epoch
        return members

    @torch.no_grad()
    def predict_proba(self, dataset, *, batch_size=256, device="cpu"):
        model = self.model.to(device).eval()
        loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False)
        parts = [torch.softmax(model(x.to(device)), dim=1).cpu() for x, _ in loader]
        self.model.cpu()
        return torch.cat(parts).double().numpy()

    def weights(self) -> dict[str, torch.Tensor]:
        """The model's state_dict, on the CPU."""
        return {key: value.detach().cpu() for key, value in self.model.state_dict().items()}

    @classmethod
    def from_weights(cls, meta, weights, path):
        """The model rebuilt (`build_model`) with the state_dict `weights`, in eval mode."""
        try:
            model = build_model(meta["model"]["name"], meta["model"]["config"])
            model.load_state_dict(weights)
        except (KeyError, TypeError, ValueError, RuntimeError) as error:
            message = " ".join(str(error).splitlines()[:1])
            raise ValueError(f"cannot rebuild the model: {message}") from None
        return cls(meta, model.eval(), path)


class ClassicalClassifier(Classifier):
    """A classical scikit-learn model (`diagnosis.classical`): `model` is the fitted Pipeline, which
    reads the `window_features` of ``raw`` windows."""

    kind = "sklearn"
    file_name = "model.skops"
    weights_key = "estimator"
    distributed = False

    @classmethod
    def model_config(cls, config, dataset):
        """{}: a classical model is rebuilt from its fitted Pipeline, not from a config."""
        return {}

    @staticmethod
    def check_input(dataset):
        check_classical_input(dataset)

    @property
    def torch_threads(self):
        return None

    def fit(self, train, val=None):
        """One fit of ``make_classical(name, hyper_parameters.seed)`` on the features of `train` (no
        epochs; `val` is not read: the validation windows only score it)."""
        self.model = make_classical(self.name, self.hyper_parameters.seed)
        self.model.fit(window_features(train), train.labels)
        self.history_, self.best_epoch_ = [], None
        return self

    def predict_proba(self, dataset, *, batch_size=256, device="cpu"):
        # batch_size and device are a neural model's: the Pipeline reads all features at once
        columns = self.model.classes_  # indices into label_names seen in training
        proba = np.zeros((len(dataset), len(self.label_names)))
        proba[:, columns] = self.model.predict_proba(window_features(dataset))
        return proba

    def weights(self):
        """The fitted Pipeline."""
        return self.model

    @classmethod
    def from_weights(cls, meta, weights, path):
        """The Pipeline `weights`, once `check_fitted` found its arrays consistent."""
        try:
            check_fitted(weights)
        except ValueError as error:
            raise ValueError(f"refused: {error}") from None
        return cls(meta, weights, path)


def _silent(message: str) -> None:
    """A log that drops the progress lines."""


def classifier_class(name: str) -> type[Classifier]:
    """The `Classifier` subclass of model `name` (a classical or a neural model's)."""
    return ClassicalClassifier if name in CLASSICAL else NeuralClassifier
