"""Trained models on disk: the checkpoint dict, its data fingerprint, saving and loading.

A run directory (`diagnosis train --out DIR`) holds one model file:

- ``model.pt`` for the neural models (`diagnosis.models`): a dict of plain Python values and
  tensors written with `torch.save`, loadable with ``torch.load(path, weights_only=True)``
  (no pickled code);
- ``model.skops`` for the scikit-learn baselines (`diagnosis.baselines`): the same dict with
  the fitted Pipeline under ``"estimator"`` in place of ``"state_dict"``, written with
  `skops.io.dump`. skops rebuilds objects without unpickling: loading refuses any type
  outside its defaults and SKLEARN_TRUSTED_TYPES, and the loaded Pipeline is checked
  (`diagnosis.baselines.check_fitted`) before it predicts. Run directories of older
  versions hold ``model.joblib`` (a pickle, which can run code when loaded): they are refused
  with a request to retrain, never loaded.

The dict (``FORMAT``, version ``FORMAT_VERSION``):

- ``format``, ``format_version``; ``bearingsim_version`` that wrote it (provenance only);
- ``model``: ``{"name": ..., "config": ...}`` (`build_model(name, config)` rebuilds it);
- ``state_dict`` (torch) or ``estimator`` (scikit-learn);
- ``label_names``: class names, index = output unit;
- ``input``: `WindowDataset.input_config` (channels, window, hop, model rate fs, representation
  config): ``WindowDataset(path, **input)`` prepares any file for the model;
- ``training``: the hyper-parameters (`diagnosis.training.TrainConfig` as a dict), the
  window and hop as given (e.g. "10rev"; ``input`` holds the points they resolved to);
- ``data``: the training file's fingerprint (`data_fingerprint`).

`load_checkpoint` takes a run directory or a model file and rebuilds the model; a file of
another format or format version raises `CheckpointError`.

`ensemble_checkpoint` averages trained neural models of the same classes and input into one
``model.pt`` of model ``"ensemble"`` (`diagnosis.models.Ensemble`), the same format: its
``training`` and ``data`` are ``{"members": [...]}``, each member's own, and ``model.config``
lists the members' models; every command that reads a model reads it.
"""

from __future__ import annotations

import hashlib
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
import torch
from torch import nn

from datagen import __version__
from datagen.io import atomic_output, read_dataset

from .baselines import check_fitted
from .data import WindowDataset
from .models import ENSEMBLE, Ensemble, build_model

FORMAT = "bearingsim-diagnosis-model"
FORMAT_VERSION = 1
TORCH_FILE = "model.pt"
SKLEARN_FILE = "model.skops"
MODEL_FILES = {TORCH_FILE: "torch", SKLEARN_FILE: "sklearn"}
"""Model file name in a run directory -> kind of model it holds."""
JOBLIB_FILE = "model.joblib"
"""The baselines' file of earlier bearingsim versions, a joblib pickle (refused, never
loaded)."""
SKLEARN_TRUSTED_TYPES = [
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.model_selection._split.StratifiedKFold",
    "sklearn.tree._tree.Tree",  # its node indices are checked by check_fitted
]
"""The types in a baseline's file beyond skops' own trusted defaults (what
`skops.io.get_untrusted_types` reports for the "rf" and "svm" Pipelines); a file with any
other is refused."""


class CheckpointError(ValueError):
    """A file is not a model file of this format and version."""


def data_fingerprint(path: str | Path) -> dict:
    """Identity of a dataset file: ``{"file": name, "sha256": hex, "samples": N}``, the hash
    over its labels (int32 little-endian), its label names (one per line) and its ``config``
    attribute, so regenerating the same config and seed gives the same fingerprint."""
    meta = read_dataset(path, load_signals=False)
    digest = hashlib.sha256(np.ascontiguousarray(meta.labels, dtype="<i4").tobytes())
    digest.update("\n".join(meta.label_names).encode())
    digest.update(meta.config.encode())
    return {"file": Path(path).name, "sha256": digest.hexdigest(), "samples": meta.shape[0]}


def checkpoint_dict(
    *,
    model_name: str,
    model_config: dict,
    label_names: Sequence[str],
    input_config: dict,
    training: dict,
    data: dict,
) -> dict:
    """The checkpoint's metadata (everything but the weights or estimator), plain types."""
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "bearingsim_version": __version__,
        "model": {"name": model_name, "config": dict(model_config)},
        "label_names": list(label_names),
        "input": dict(input_config),
        "training": dict(training),
        "data": dict(data),
    }


def save_checkpoint(directory: str | Path, meta: dict, model) -> Path:
    """Write `meta` (`checkpoint_dict`) with `model`, an `nn.Module` (its CPU state_dict, to
    ``model.pt``) or a fitted scikit-learn estimator (to ``model.skops``), atomically into
    `directory` (which must exist). Returns the file written."""
    directory = Path(directory)
    if isinstance(model, nn.Module):
        state = {key: value.detach().cpu() for key, value in model.state_dict().items()}
        path = directory / TORCH_FILE
        with atomic_output(path) as temporary:
            torch.save({**meta, "state_dict": state}, temporary)
    else:
        import skops.io

        path = directory / SKLEARN_FILE
        with atomic_output(path) as temporary:
            skops.io.dump({**meta, "estimator": model}, temporary)
    return path


@dataclass
class TrainedModel:
    """A model loaded from a run directory, with what it needs to read a dataset file.

    kind: "torch" or "sklearn"; model: the `nn.Module` (in eval mode, on the CPU) or the
    fitted Pipeline; meta: the checkpoint dict without the weights; path: the model file."""

    kind: str
    model: object
    meta: dict
    path: Path

    @property
    def name(self) -> str:
        return self.meta["model"]["name"]

    @property
    def label_names(self) -> list[str]:
        return self.meta["label_names"]

    @property
    def input_config(self) -> dict:
        return self.meta["input"]

    def dataset(self, path: str | Path, samples=None) -> WindowDataset:
        """The windows of dataset file `path` as the model reads them (its channels, window,
        hop, rate and representation); `samples` as in `WindowDataset`."""
        return WindowDataset(path, samples=samples, **self.input_config)


def ensemble_checkpoint(members: Sequence[TrainedModel]) -> tuple[dict, Ensemble]:
    """The checkpoint metadata and the `Ensemble` of trained neural `members` (at least two),
    with their weights, for `save_checkpoint`. Raises CheckpointError naming the member file
    that is a scikit-learn baseline or an ensemble, or whose label names or input (channels,
    window, hop, rate, representation) differ from the first member's."""
    if len(members) < 2:
        raise CheckpointError(f"an ensemble needs at least 2 models, got {len(members)}")
    first = members[0]
    for member in members:
        if member.kind != "torch":
            raise CheckpointError(
                f"{member.path}: a scikit-learn baseline; an ensemble averages neural models"
            )
        if member.name == ENSEMBLE:
            raise CheckpointError(
                f"{member.path}: an ensemble already; list the runs of its members instead"
            )
        for field in ("label_names", "input"):
            if member.meta[field] != first.meta[field]:
                raise CheckpointError(
                    f"{member.path}: {field} {member.meta[field]!r} differ from those of "
                    f"{first.path} ({first.meta[field]!r}); ensemble members must share them"
                )
    model = Ensemble([member.meta["model"] for member in members])
    for target, member in zip(model.members, members, strict=True):
        target.load_state_dict(member.model.state_dict())
    meta = checkpoint_dict(
        model_name=ENSEMBLE,
        model_config=model.config,
        label_names=first.label_names,
        input_config=first.input_config,
        training={"members": [member.meta["training"] for member in members]},
        data={"members": [member.meta["data"] for member in members]},
    )
    return meta, model.eval()


def _model_file(path: Path) -> Path:
    if path.is_dir():
        for name in MODEL_FILES:
            if (path / name).is_file():
                return path / name
        if (path / JOBLIB_FILE).is_file():
            _refuse_joblib(path / JOBLIB_FILE)
        raise CheckpointError(f"{path}: no {' or '.join(MODEL_FILES)} in this run directory")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such run directory or model file")
    if path.suffix == ".joblib":
        _refuse_joblib(path)
    if path.name not in MODEL_FILES and path.suffix not in {".pt", ".skops"}:
        raise CheckpointError(f"{path}: a model file ends in .pt (torch) or .skops (scikit-learn)")
    return path


def _refuse_joblib(path: Path) -> NoReturn:
    raise CheckpointError(
        f"{path}: a baseline pickled by an older bearingsim; not loaded, since unpickling can "
        f"run any code the file holds: retrain it with diagnosis train (it writes {SKLEARN_FILE})"
    )


def _read_skops(path: Path) -> object:
    """The content of a skops file, refusing types outside skops' defaults and
    SKLEARN_TRUSTED_TYPES (skops rebuilds objects from a JSON schema; nothing is unpickled)."""
    import skops.io
    from skops.io.exceptions import UntrustedTypesFoundException

    try:
        return skops.io.load(path, trusted=SKLEARN_TRUSTED_TYPES)
    except UntrustedTypesFoundException:
        found = skops.io.get_untrusted_types(file=path)
        extra = sorted(set(found) - set(SKLEARN_TRUSTED_TYPES))
        raise CheckpointError(
            f"{path}: refused: holds types a baseline never does ({', '.join(extra)})"
        ) from None
    except Exception as error:  # any failure to parse an untrusted file: not a model file
        raise CheckpointError(
            f"{path}: not a {FORMAT} file (skops.io.load failed: {type(error).__name__})"
        ) from None


def _read(path: Path) -> tuple[str, dict]:
    if path.suffix != ".pt":
        return "sklearn", _read_skops(path)
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, KeyError) as error:
        raise CheckpointError(
            f"{path}: not a {FORMAT} file (torch.load(weights_only=True) failed: "
            f"{type(error).__name__})"
        ) from None
    return "torch", content


def load_checkpoint(path: str | Path) -> TrainedModel:
    """The model of a run directory (its ``model.pt`` or ``model.skops``) or of a model
    file, rebuilt and in eval mode. Raises CheckpointError for a file of another format or
    format version (naming both versions and the bearingsim that wrote it), a baseline that
    holds untrusted types or inconsistent fitted arrays, or a ``model.joblib`` of an older
    version (never loaded); FileNotFoundError for a missing path."""
    path = _model_file(Path(path))
    kind, content = _read(path)
    if not isinstance(content, dict) or content.get("format") != FORMAT:
        found = content.get("format") if isinstance(content, dict) else type(content).__name__
        raise CheckpointError(f"{path}: format {found!r} is not {FORMAT!r}")
    version = content.get("format_version")
    if version != FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: format_version {version!r} is not supported (expected {FORMAT_VERSION}); "
            f"written by bearingsim {content.get('bearingsim_version', '?')}, this is "
            f"bearingsim {__version__}"
        )
    weights = "state_dict" if kind == "torch" else "estimator"
    if weights not in content:
        raise CheckpointError(f"{path}: no {weights!r} in the {kind} model file")
    meta = {key: value for key, value in content.items() if key != weights}
    if kind == "sklearn":
        try:
            check_fitted(content[weights])
        except ValueError as error:
            raise CheckpointError(f"{path}: refused: {error}") from None
        return TrainedModel(kind, content[weights], meta, path)
    try:
        model = build_model(meta["model"]["name"], meta["model"]["config"])
        model.load_state_dict(content[weights])
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        message = " ".join(str(error).splitlines()[:1])
        raise CheckpointError(f"{path}: cannot rebuild the model: {message}") from None
    return TrainedModel(kind, model.eval(), meta, path)
