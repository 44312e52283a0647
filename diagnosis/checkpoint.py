"""Trained models on disk: the checkpoint dict, its data fingerprint, saving and loading.

A run directory (`diagnosis train --out DIR`) holds one model file:

- ``model.pt`` for the neural models (`diagnosis.models`): a dict of plain Python values and
  tensors written with `torch.save`, loadable with ``torch.load(path, weights_only=True)``
  (no pickled code);
- ``model.json`` for the envelope method (`diagnosis.envelope`): the same dict as JSON text,
  its thresholds under ``"thresholds"``; numbers and names only, read with `json.loads`;
- ``model.skops`` for the classical models (`diagnosis.classical`): the same dict with
  the fitted Pipeline under ``"estimator"`` in place of ``"state_dict"``, written with
  `skops.io.dump`. skops rebuilds objects without unpickling: loading refuses any type
  outside its defaults and SKLEARN_TRUSTED_TYPES, and the loaded Pipeline is checked
  (`diagnosis.classical.check_fitted`) before it predicts. Run directories of older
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
- ``data``: the training file's fingerprint (`data_fingerprint`), and its healthy-baseline
  record (``healthy_baseline``, `datagen.baseline`) where it has one;
- ``bearing``: the training file's bearing (`diagnosis.metadata.bearing_record`: name and
  fault orders), which evaluate, predict and transfer compare with the data's (none in a file
  written before, or in a model.json: its config holds them);
- ``checkpoint_sha256`` (``model.pt``, ``model.json``): `checkpoint_digest` of the rest and
  the state_dict or thresholds, compared on every load (a flipped byte in a weight or a label
  name changes predictions and nothing else shows it, and an edited threshold of the JSON text
  reads as any other; a skops file is a zip whose members carry a CRC). A file without it
  (written before) is loaded; a ``model.json`` with a warning, its text being easy to edit.

`save_checkpoint` writes a `diagnosis.estimators.Classifier` of either kind;
`load_checkpoint` takes a run directory or a model file and rebuilds it; a file of another
format or format version raises `CheckpointError`.

`ensemble_checkpoint` averages trained neural models of the same classes and input into one
``model.pt`` of model ``"ensemble"`` (`diagnosis.models.Ensemble`), the same format: its
``training`` and ``data`` are ``{"members": [...]}``, each member's own, and ``model.config``
lists the members' models; every command that reads a model reads it.
"""

from __future__ import annotations

import hashlib
import json
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import torch

from datagen import __version__
from datagen.io import atomic_output

from .envelope import EnvelopeClassifier
from .estimators import ClassicalClassifier, Classifier, NeuralClassifier
from .metadata import FORMAT, FORMAT_VERSION, checkpoint_dict
from .models import ENSEMBLE, Ensemble

MODEL_FILES = {
    kind.file_name: kind for kind in (NeuralClassifier, ClassicalClassifier, EnvelopeClassifier)
}
"""Model file name in a run directory -> the `Classifier` it holds."""
TORCH_FILE = NeuralClassifier.file_name
SKLEARN_FILE = ClassicalClassifier.file_name
_KINDS = {Path(name).suffix: kind for name, kind in MODEL_FILES.items()}
"""Model file suffix (any model file's) -> the `Classifier` it holds."""
JOBLIB_FILE = "model.joblib"
"""The classical models' file of earlier bearingsim versions, a joblib pickle (refused, never
loaded)."""
SKLEARN_TRUSTED_TYPES = [
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.model_selection._split.StratifiedKFold",
    "sklearn.tree._tree.Tree",  # its node indices are checked by check_fitted
]
"""The types in a classical model's file beyond skops' own trusted defaults (what
`skops.io.get_untrusted_types` reports for the "rf" and "svm" Pipelines); a file with any
other is refused."""


class CheckpointError(ValueError):
    """A file is not a model file of this format and version."""


CHECKSUM = "checkpoint_sha256"
DIGESTED = (".pt", ".json")
"""The model files that carry a CHECKSUM (a skops file is a zip whose members carry a CRC)."""


def checkpoint_digest(meta: dict, weights: dict) -> str:
    """SHA-256 over a checkpoint: its metadata (as JSON) and its weights by name: each
    tensor's name, dtype, shape and bytes (a state_dict), or each value's name and repr (the
    envelope's thresholds)."""
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True, default=repr).encode())
    for name in sorted(weights):
        value = weights[name]
        if not isinstance(value, torch.Tensor):
            digest.update(f"|{name}|{value!r}|".encode())
            continue
        tensor = value.detach().cpu().contiguous()
        digest.update(f"|{name}|{tensor.dtype}|{tuple(tensor.shape)}|".encode())
        digest.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return digest.hexdigest()


def save_checkpoint(directory: str | Path, trained: Classifier) -> Path:
    """Write the checkpoint of `trained` atomically into `directory`.

    Parameters
    ----------
    directory
        A run directory, which must exist.
    trained
        A fitted classifier: its `meta` (`checkpoint_dict`) and its weights, a neural model's
        CPU state_dict (``model.pt``, `torch.save`) or a classical model's Pipeline
        (``model.skops``, `skops.io.dump`).

    Returns
    -------
    pathlib.Path
        The file written; the other kind's model file of an earlier run in `directory` is
        removed, so that the directory loads as this model.
    """
    path = Path(directory) / trained.file_name
    content = {**trained.meta, trained.weights_key: trained.weights()}
    if path.suffix in DIGESTED:
        content[CHECKSUM] = checkpoint_digest(trained.meta, content[trained.weights_key])
    with atomic_output(path) as temporary:
        _WRITERS[path.suffix](content, temporary)
    for stale in set(MODEL_FILES) - {path.name}:  # a run directory holds one model
        (path.parent / stale).unlink(missing_ok=True)
    return path


def _dump_skops(content: dict, path: Path) -> None:
    import skops.io

    skops.io.dump(content, path)


def _dump_json(content: dict, path: Path) -> None:
    path.write_text(json.dumps(content, indent=2) + "\n")


_WRITERS = {".pt": torch.save, ".skops": _dump_skops, ".json": _dump_json}
"""Model file suffix -> the writer of its checkpoint dict."""


def ensemble_checkpoint(members: Sequence[Classifier]) -> NeuralClassifier:
    """The `Ensemble` of trained neural models, with their weights, for `save_checkpoint`.

    Parameters
    ----------
    members
        At least two loaded models (`load_checkpoint`) of the same label names and input.

    Returns
    -------
    NeuralClassifier
        The ensemble, in eval mode, with its checkpoint metadata.

    Raises
    ------
    CheckpointError
        Naming the member file that is a classical (scikit-learn) model or an ensemble, or
        whose label names, input (channels, window, hop, rate, representation) or bearing
        differ from the first member's.
    """
    if len(members) < 2:
        raise CheckpointError(f"an ensemble needs at least 2 models, got {len(members)}")
    first = members[0]
    for member in members:
        if not isinstance(member, NeuralClassifier):
            raise CheckpointError(
                f"{member.path}: a classical (scikit-learn) classifier; an ensemble averages "
                "neural models"
            )
        if member.name == ENSEMBLE:
            raise CheckpointError(
                f"{member.path}: an ensemble already; list the runs of its members instead"
            )
        for field in ("label_names", "input", "bearing"):
            if member.meta.get(field) != first.meta.get(field):
                raise CheckpointError(
                    f"{member.path}: {field} {member.meta.get(field)!r} differ from those of "
                    f"{first.path} ({first.meta.get(field)!r}); ensemble members must share them"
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
    if "bearing" in first.meta:  # members written before the bearing was recorded have none
        meta["bearing"] = first.meta["bearing"]
    return NeuralClassifier(meta, model.eval())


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
    if path.suffix not in _KINDS:
        raise CheckpointError(
            f"{path}: a model file ends in .pt (torch), .skops (scikit-learn) or .json (envelope)"
        )
    return path


def _refuse_joblib(path: Path) -> NoReturn:
    raise CheckpointError(
        f"{path}: a classical classifier pickled by an older bearingsim; not loaded, since "
        "unpickling can "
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
            f"{path}: refused: holds types a classical classifier never does ({', '.join(extra)})"
        ) from None
    except Exception as error:  # any failure to parse an untrusted file: not a model file
        raise CheckpointError(
            f"{path}: not a {FORMAT} file (skops.io.load failed: {type(error).__name__})"
        ) from None


def _read_torch(path: Path) -> object:
    """The content of a torch file, read with ``weights_only=True`` (no pickled code)."""
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, RuntimeError, EOFError, ValueError, KeyError) as error:
        raise CheckpointError(
            f"{path}: not a {FORMAT} file (torch.load(weights_only=True) failed: "
            f"{type(error).__name__})"
        ) from None
    except Exception as error:  # any failure on damaged bytes: [Errno 22] of a truncated zip
        detail = f": {error.strerror}" if isinstance(error, OSError) and error.strerror else ""
        raise CheckpointError(
            f"{path}: damaged or truncated, cannot be read ({type(error).__name__}{detail}); "
            "retrain or restore it"
        ) from None


def _stored_digest(meta: dict, weights, suffix: str) -> str | None:
    """`checkpoint_digest` of a stored checkpoint; None where its weights are no dict of
    names (a malformed file), or a model.pt's no state_dict."""
    tensors = suffix == ".pt"
    if not isinstance(weights, dict) or not all(
        isinstance(key, str) and (isinstance(value, torch.Tensor) or not tensors)
        for key, value in weights.items()
    ):
        return None
    return checkpoint_digest(meta, weights)


def _read_json(path: Path) -> object:
    """The content of a JSON model file (plain values; nothing is executed)."""
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CheckpointError(f"{path}: not a {FORMAT} file (not JSON: {error})") from None


_READERS = {".pt": _read_torch, ".skops": _read_skops, ".json": _read_json}
"""Model file suffix -> the reader of its content."""


def load_checkpoint(path: str | Path) -> Classifier:
    """The model of a run directory or of a model file, rebuilt.

    Parameters
    ----------
    path
        A run directory (its ``model.pt`` or ``model.skops``) or a model file.

    Returns
    -------
    Classifier
        A `NeuralClassifier` (in eval mode, on the CPU) or a `ClassicalClassifier`.

    Raises
    ------
    CheckpointError
        For a file of another format or format version (naming both versions and the
        bearingsim that wrote it), a classical model that holds untrusted types or inconsistent
        fitted arrays, or a ``model.joblib`` of an older version (never loaded).
    FileNotFoundError
        For a missing path.
    """
    path = _model_file(Path(path))
    content = _READERS[path.suffix](path)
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
    kind = _KINDS[path.suffix]
    if kind.weights_key not in content:
        raise CheckpointError(f"{path}: no {kind.weights_key!r} in the {kind.kind} model file")
    meta = {key: value for key, value in content.items() if key not in (kind.weights_key, CHECKSUM)}
    checksum = content.get(CHECKSUM)
    weights = content[kind.weights_key]
    if checksum is not None and checksum != _stored_digest(meta, weights, path.suffix):
        raise CheckpointError(
            f"{path}: the model does not match its checksum: the file is damaged or was edited; "
            "retrain or restore it"
        )
    try:
        trained = kind.from_weights(meta, weights, path)
    except ValueError as error:
        raise CheckpointError(f"{path}: {error}") from None
    if checksum is None and path.suffix == ".json":
        trained.log(
            f"warning: {path}: no {CHECKSUM} (written by bearingsim "
            f"{content.get('bearingsim_version', '?')}): an edit of its thresholds would go "
            "unnoticed; run diagnosis envelope again to write one"
        )
    return trained
