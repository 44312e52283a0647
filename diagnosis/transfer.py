"""Sim-to-real transfer: train on a labelled source file (simulated), evaluate on a target
file (real), with or without domain adaptation.

`transfer(source, target, out, config)` trains `config.training.model` on the source as
`diagnosis train` does (split, Adam, early stopping on the source validation loss) and scores
it on the target with classes matched by name (`diagnosis.evaluation.classification_report`:
the model keeps every source class, and predicting one the target lacks is an error).
Methods (`TRANSFER_METHODS`):

- ``none``: the source-only model, the plain sim-to-real number;
- ``adabn``: the source-only model with every batch-norm layer's statistics recomputed on the
  target windows, no gradient step (AdaBN: Li, Wang, Shi, Liu & Hou, "Revisiting Batch
  Normalization For Practical Domain Adaptation", arXiv:1603.04779, 2016);
- ``coral``: cross-entropy on source batches + weight x the Deep CORAL loss between the
  `features()` of a source and a target batch (Sun & Saenko, "Deep CORAL: Correlation
  Alignment for Deep Domain Adaptation", ECCV 2016 workshops);
- ``mmd``: the same with a multi-kernel Gaussian MMD (Long, Cao, Wang & Jordan, "Learning
  Transferable Features with Deep Adaptation Networks", ICML 2015);
- ``dann``: a domain classifier on `features()` behind a gradient reversal layer, its
  coefficient ramped 2 / (1 + exp(-10 p)) - 1 over the share p of training done (Ganin et
  al., "Domain-Adversarial Training of Neural Networks", JMLR 17(59), 2016);
- ``selftrain``: AdaBN, then fine-tuning on the target windows whose predicted class the
  squared envelope spectrum supports (`diagnosis.selftrain`: pseudo-labels checked by the
  envelope method's call on the window's sample at a false-alarm probability
  `evidence_false_alarm`),
  next to source windows, as finetune does with labelled ones;
- ``finetune``: the source-only model fine-tuned on `target_labels` labelled target windows
  per class, drawn from whole recordings held out of the test set (`finetune_split`), by
  `finetune_networks`: the whole network, a fixed number of Adam steps, each on a class-balanced
  batch of the labelled windows (at random offsets within their samples) plus a weighted
  source batch, batch-norm statistics kept at the source's.

The unsupervised methods are transductive (the standard protocol): the unlabelled windows they
adapt to are the target windows they are scored on; their labels are never read. A target
with unlabelled recordings (`datagen.faults.UNKNOWN`: a machine whose state nobody knows)
gets no score: its report is `diagnosis.reports.verdict_report` (a verdict and the mean
probabilities per recording), its source-only figures are null and no confusion.png is
written; finetune, which learns from target labels, refuses it. The run
directory gets ``model.pt`` (a `diagnosis train` checkpoint plus a ``transfer`` record),
``metrics.json``, ``confusion.png`` and ``embedding.png``, each written atomically once the
run succeeded, the model last.

Every report of the run (``report``, ``source_only_report``) calls its classes by the decision
rule `decision` (`diagnosis.decisions`): ``network``, the class of the highest probability
(per recording: of the mean probability), or ``lines``, the network's call where the squared
envelope spectrum of the window (of the recording: in more than half its windows) shows that
class's lines at the false-alarm probability `evidence_false_alarm`, else its second choice
where so supported or healthy, else healthy. With ``lines``, metrics.json and the checkpoint's
``transfer`` record hold ``decision`` (the rule, its false-alarm probability, the thresholds
and the share of a recording's windows its lines must be present in),
and metrics.json ``network_report``, the adapted model's report under the ``network`` rule: both
decisions of the same trained models.

This module runs a transfer and writes its report. Each method is a `TransferMethod` in the
registry `TRANSFER_METHODS` (its checks, parameters, held-out samples, preparation and the
adaptation of each member); the computations are `diagnosis.adaptation` (adabn; coral, mmd and
dann, with the losses of `diagnosis.losses`), `diagnosis.selftrain` and `diagnosis.finetune`.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar

import numpy as np
import torch

from datagen.baseline import baseline_samples
from datagen.io import Dataset, file_sha256

from .adaptation import adapt_batch_norm, alignment_objective
from .checkpoint import ensemble_checkpoint, save_checkpoint
from .config import TrainConfig
from .data import WindowDataset, read_metadata
from .decisions import DECISIONS, NETWORK, RECORDING_SUPPORT, LineDecision
from .distributed import World
from .envelope import check_false_alarm
from .estimators import NeuralClassifier
from .finetune import (
    FINETUNE_OFFSETS,
    finetune_networks,
    finetune_split,
    offset_windows,
    target_recordings,
)
from .fitting import Log, log_to_stderr, member_logs
from .groups import GroupTable, recording_groups
from .losses import DOMAIN_HIDDEN, MMD_BANDWIDTHS
from .metadata import bearing_mismatch, bearing_record, bearing_warning, built_on, data_fingerprint
from .metrics import DEFAULT_BANDS, NETWORK_DECISION, unlabelled_windows
from .models import MODELS
from .plots import plot_confusion, plot_embedding
from .reports import is_scored, refuse_unlabelled_groups, share_text, window_report, write_json
from .resampling import missing_band
from .selftrain import line_evidence, physics_pseudo_labels, pseudo_labelled
from .speeds import SPEED_MODES, recording_speeds
from .stacking import Stacked, unstacked
from .training import (
    METRICS_FILE,
    check_memory,
    check_split_classes,
    resolve_device,
    resolve_windows,
    split_samples,
    thread_text,
    training_meta,
    window_dataset,
    window_text,
)

CONFUSION_FILE = "confusion.png"
EMBEDDING_FILE = "embedding.png"
FINETUNE_LR_FACTOR = 1.0
"""Default fine-tuning learning rate, as a share of the source training's."""
FINETUNE_STEPS = 200
"""Default number of fine-tuning steps (batches)."""
FINETUNE_SOURCE_WEIGHT = 1.0
"""Default weight of the source batches' cross-entropy next to the labelled target windows'
during fine-tuning. Lower weights let the real labels overrule the simulated classes where
the two disagree, and overfit the labelled recordings sooner; on CWRU no weight in 0-1 was
better at every K and label protocol (docs/diagnosis/transfer.md)."""
LABEL_RECORDINGS = ("fewest", "spread")
"""How `finetune_split` picks the recordings that give a class's labelled windows."""
EVIDENCE_FALSE_ALARM = 0.01
"""The false-alarm probability of the envelope line check, per window (selftrain's
pseudo-labels, the ``lines`` decision)."""
TRANSDUCTIVE = (
    "transductive: the unlabelled target windows used for adaptation are the target windows "
    "evaluated (their labels are not read)"
)


@dataclass(frozen=True)
class TransferConfig:
    """The settings of `transfer`; checked when made.

    Parameters
    ----------
    method : str
        One of `TRANSFER_METHODS` (default ``selftrain``, chosen by the development-set rule,
        docs/experiments.md V9): ``none`` (the source-only model), ``adabn``, ``coral``,
        ``mmd``, ``dann``, ``selftrain`` (unsupervised, on the unlabelled target windows) or
        ``finetune`` (on `target_labels` labelled target windows per class); module docstring.
    training : TrainConfig
        The source training, of a neural model (`channels` None: the channels both files
        have, in the source's order).
    target_labels : int or None
        Labelled target windows per class, ``finetune`` only.
    adapt_weight : float
        Weight of the coral / mmd / dann loss next to the cross-entropy.
    finetune_lr : float or None
        Adam learning rate of the fine-tuning (None: `FINETUNE_LR_FACTOR` x training.lr).
    finetune_steps : int
        Its number of Adam steps.
    finetune_source_weight : float
        The weight of the source batches' cross-entropy (`finetune_networks`; 0: the labelled
        target windows only).
    label_recordings : str
        Where a class's labelled windows come from (`finetune_split`): ``"fewest"``
        recordings that hold them, or ``"spread"`` over as many recordings as there are
        labels.
    label_seed : int or None
        The seed of that draw (None: training.seed), so that runs at several training seeds
        can share their labelled windows and test windows (and be averaged with
        ``diagnosis ensemble``).
    evidence_false_alarm : float
        The false-alarm probability of the envelope line check, per window: ``selftrain``'s
        pseudo-labels and the ``lines`` decision.
    members : int
        Models trained and adapted at the training seeds seed, seed + 1, ...; more than one
        are averaged into one model (a seed ensemble, `diagnosis.checkpoint.
        ensemble_checkpoint`), which is scored and saved. Default 3: on the development rigs
        it raised the balanced accuracy and the healthy recall over one model
        (docs/experiments.md, V8 and V9).
    decision : str
        How the reports call a class (`diagnosis.decisions.DECISIONS`): ``network`` (default:
        the highest probability, per recording the highest mean probability) or ``lines``
        (the network's call where the envelope's lines support it, else its second choice
        where they do or it is healthy, else healthy; per recording the same rule on its mean
        probabilities and the lines present in more than half its windows: lines that repeat
        through a recording, not one window's chance crossing). Any method; the samples must
        resolve the fault lines (the evidence reads 1 s of each, `diagnosis.selftrain.
        line_evidence`).
    speed : str
        The target windows' shaft speed (`diagnosis.speeds.SPEED_MODES`): ``stated`` (default:
        the file's condition ``rpm``) or ``recording`` (each recording's, estimated once from
        its whole length, `diagnosis.speeds.recording_speeds`; the stated speed where no shaft
        comb is found, with a warning); it places the order input's bins and centres the line
        evidence's speed search.

    Raises
    ------
    ValueError
        Naming the field: an unknown method, a classical model, an option the method does not
        take or a value out of range.

    References
    ----------
    .. [1] Y. Li, N. Wang, J. Shi, J. Liu, X. Hou, "Revisiting Batch Normalization For
       Practical Domain Adaptation", arXiv:1603.04779, 2016: ``adabn``.
    .. [2] B. Sun, K. Saenko, "Deep CORAL: Correlation Alignment for Deep Domain
       Adaptation", ECCV 2016 workshops: ``coral``.
    .. [3] M. Long, Y. Cao, J. Wang, M. I. Jordan, "Learning Transferable Features with Deep
       Adaptation Networks", ICML 2015: ``mmd``.
    .. [4] Y. Ganin et al., "Domain-Adversarial Training of Neural Networks", JMLR 17(59),
       2016: ``dann``.
    """

    method: str = "selftrain"
    training: TrainConfig = field(default_factory=TrainConfig)
    target_labels: int | None = None
    adapt_weight: float = 1.0
    finetune_lr: float | None = None
    finetune_steps: int = FINETUNE_STEPS
    finetune_source_weight: float = FINETUNE_SOURCE_WEIGHT
    label_recordings: str = "fewest"
    label_seed: int | None = None
    members: int = 3
    evidence_false_alarm: float = EVIDENCE_FALSE_ALARM
    decision: str = NETWORK
    speed: str = SPEED_MODES[0]

    def __post_init__(self):
        if self.method not in TRANSFER_METHODS:
            raise ValueError(
                f"unknown transfer method {self.method!r}; allowed: {', '.join(TRANSFER_METHODS)}"
            )
        if self.training.model not in MODELS:
            raise ValueError(
                f"model {self.training.model!r}: transfer trains the neural models "
                f"{', '.join(MODELS)}"
            )
        self.transfer_method.check()
        if not self.adapt_weight > 0:
            raise ValueError(f"adapt_weight must be > 0, got {self.adapt_weight}")
        if self.finetune_lr is not None and not self.finetune_lr > 0:
            raise ValueError(f"finetune_lr must be > 0, got {self.finetune_lr}")
        if self.finetune_steps < 1:
            raise ValueError(f"finetune_steps must be >= 1, got {self.finetune_steps}")
        if not self.finetune_source_weight >= 0:
            raise ValueError(
                f"finetune_source_weight must be >= 0, got {self.finetune_source_weight}"
            )
        check_false_alarm(self.evidence_false_alarm, "evidence_false_alarm")
        if self.members < 1:
            raise ValueError(f"members must be >= 1, got {self.members}")
        if self.decision not in DECISIONS:
            raise ValueError(f"unknown decision {self.decision!r}; allowed: {', '.join(DECISIONS)}")
        if self.speed not in SPEED_MODES:
            raise ValueError(f"unknown speed {self.speed!r}; allowed: {', '.join(SPEED_MODES)}")
        if self.label_recordings not in LABEL_RECORDINGS:
            raise ValueError(
                f"label_recordings {self.label_recordings!r} is not one of "
                f"{', '.join(LABEL_RECORDINGS)}"
            )

    @property
    def transfer_method(self) -> TransferMethod:
        """The method of `method` (`TRANSFER_METHODS`) with these settings."""
        return TRANSFER_METHODS[self.method](self)

    @property
    def label_draw_seed(self) -> int:
        """The seed of finetune's draw of labelled windows: label_seed, else training.seed."""
        return self.training.seed if self.label_seed is None else self.label_seed

    @property
    def tuning_lr(self) -> float:
        """The learning rate of finetune's and selftrain's fine-tuning: finetune_lr, else
        FINETUNE_LR_FACTOR x training.lr."""
        return self.finetune_lr or FINETUNE_LR_FACTOR * self.training.lr

    def parameters(self) -> dict:
        """`TransferMethod.parameters` of `transfer_method`."""
        return self.transfer_method.parameters()


@dataclass(frozen=True)
class TransferRun:
    """What the methods of one transfer read: the settings, the source's training and
    validation windows, the target's windows (those the unsupervised methods adapt to, with
    `rpm`, the reference speed of the windows' revolutions), each target class's index among
    the model's (`label_mapping`), where the models train and where the progress lines go."""

    config: TransferConfig
    train_set: WindowDataset
    val_set: WindowDataset
    target_set: WindowDataset
    rpm: float | None
    to_model: np.ndarray
    device: torch.device
    log: Log
    evidence_by_windows: dict = field(default_factory=dict)
    """`line_evidence`'s results, by the windows' samples and starts."""

    def line_evidence(self, dataset: WindowDataset) -> tuple[np.ndarray, dict]:
        """`diagnosis.selftrain.line_evidence` of the target windows `dataset` at the
        settings' evidence_false_alarm, computed once for the same windows: selftrain's check
        and the ``lines`` decision read the same."""
        key = (dataset.samples.tobytes(), dataset.starts.tobytes())
        if key not in self.evidence_by_windows:
            false_alarm = self.config.evidence_false_alarm
            found = line_evidence(dataset, self.rpm, false_alarm, self.log)
            self.evidence_by_windows[key] = found
        return self.evidence_by_windows[key]

    def fit(self, meta: dict, objective=None) -> NeuralClassifier:
        """A neural model of checkpoint dict `meta` (its ``training``: the hyper-parameters)
        trained on the source (`NeuralClassifier.fit`; `objective` in place of the
        cross-entropy)."""
        trained = NeuralClassifier(meta, device=self.device, log=self.log, objective=objective)
        return trained.fit(self.train_set, self.val_set)

    def fit_members(self, metas: list[dict]) -> list[NeuralClassifier]:
        """The members' neural models of checkpoint dicts `metas` trained on the source at
        once (`NeuralClassifier.fit_members`), each as `fit` trains it alone."""
        return NeuralClassifier.fit_members(
            metas, self.train_set, self.val_set, device=self.device, log=self.log
        )

    def tune_members(
        self, models, windows, trainings: list[TrainConfig]
    ) -> list[tuple[torch.nn.Module, list[dict]]]:
        """`finetune_networks` of `models`, each on its labelled `windows` and seed
        (`trainings`), next to the source's training windows, at the settings' `tuning_lr`
        and `finetune_steps`."""
        return finetune_networks(
            models,
            windows,
            self.train_set,
            trainings,
            self.config.tuning_lr,
            self.config.finetune_steps,
            self.device,
            self.log,
            source_weight=self.config.finetune_source_weight,
        )


class TransferMethod(ABC):
    """A transfer method with the settings of a `TransferConfig`: `adapt` makes the adapted
    model of each source-only model; the class attributes and the other hooks say what the
    run around it does. A new method is a subclass and an entry of `TRANSFER_METHODS`."""

    unsupervised: ClassVar[bool] = True
    """Whether it adapts to the unlabelled target windows (transductive)."""
    protocol: ClassVar[str] = TRANSDUCTIVE
    """The evaluation protocol, as the checkpoint and metrics record it."""
    source_statistics: ClassVar[bool] = False
    """Whether the adapted model reads source windows with the source-only model's batch-norm
    statistics (the embedding figure's source view: domain-specific batch norm)."""

    def __init__(self, config: TransferConfig):
        self.config = config

    def check(self) -> None:
        """Raise ValueError, naming the option, for an option the method does not take."""
        for option, value in (
            ("--target-labels", self.config.target_labels),
            ("--label-seed", self.config.label_seed),
        ):
            if value is not None:
                raise ValueError(
                    f"{option} applies to method 'finetune', not {self.config.method!r}"
                )

    def parameters(self) -> dict:
        """The method's own parameters (JSON), as recorded in the checkpoint and metrics."""
        return {}

    def hold_out(self, run: TransferRun) -> tuple[np.ndarray, dict]:
        """(the target samples kept out of the test set, their adaptation record), before the
        test set is made: none."""
        return np.array([], dtype=np.int64), {}

    def prepare(self, run: TransferRun) -> dict:
        """Once before the members are trained: what `adapt` reads of the target (kept on
        the method), and its adaptation record (none)."""
        return {}

    @abstractmethod
    def adapt(
        self, run: TransferRun, training: TrainConfig, meta: dict, source_only: NeuralClassifier
    ) -> tuple[NeuralClassifier, dict]:
        """(the adapted model of checkpoint dict `meta`, its adaptation record) of the
        source-only model `source_only` of one member (`training`: its seed)."""

    def adapt_members(
        self,
        run: TransferRun,
        trainings: list[TrainConfig],
        metas: list[dict],
        source_onlys: list[NeuralClassifier],
    ) -> list[tuple[NeuralClassifier, dict]]:
        """`adapt` of every member, in order (a method that trains may train them at once)."""
        return [
            self.adapt(run, training, meta, source_only)
            for training, meta, source_only in zip(trainings, metas, source_onlys, strict=True)
        ]


class SourceOnly(TransferMethod):
    """``none``: the source-only model, the plain sim-to-real number."""

    unsupervised = False
    protocol = "source only: no target window is seen before testing"

    def adapt(self, run, training, meta, source_only):
        return source_only, {}


class AdaBN(TransferMethod):
    """``adabn``: every batch-norm layer's statistics recomputed on the target windows
    (`diagnosis.adaptation.adapt_batch_norm`), no gradient step."""

    source_statistics = True

    def adapt(self, run, training, meta, source_only):
        return self.with_target_statistics(run, [training], [meta], [source_only])[0]

    def with_target_statistics(self, run, trainings, metas, source_onlys):
        """(a copy of each source-only model with the target's batch-norm statistics, an
        empty record) per member; two or more in one pass, stacked (`diagnosis.stacking`)."""
        models = [source_only.model for source_only in source_onlys]
        batch_size = trainings[0].batch_size
        if len(models) == 1:
            adapted = [
                adapt_batch_norm(copy.deepcopy(models[0]), run.target_set, batch_size, run.device)
            ]
        else:
            stacked = adapt_batch_norm(Stacked(models), run.target_set, batch_size, run.device)
            adapted = unstacked(stacked, models)
        return [
            (NeuralClassifier(meta, model), {}) for meta, model in zip(metas, adapted, strict=True)
        ]


class FeatureAlignment(TransferMethod):
    """``coral``, ``mmd``, ``dann``: trained anew on the source with a weighted discrepancy
    between source and target features (`diagnosis.adaptation.alignment_objective`)."""

    def parameters(self):
        return {"adapt_weight": self.config.adapt_weight}

    def adapt(self, run, training, meta, source_only):
        weight = self.config.adapt_weight
        objective = alignment_objective(
            self.config.method, source_only.model.feature_dim, run.target_set, weight, training
        )
        run.log(f"adaptation: {self.config.method}, weight {weight:g}")
        adapted = run.fit(meta, objective)
        return adapted, {"history": adapted.history_, "best_epoch": adapted.best_epoch_}


class Coral(FeatureAlignment):
    """``coral``: the Deep CORAL loss (`diagnosis.losses.CoralDiscrepancy`)."""


class MMD(FeatureAlignment):
    """``mmd``: a multi-kernel Gaussian MMD (`diagnosis.losses.MMDDiscrepancy`)."""

    def parameters(self):
        return {**super().parameters(), "bandwidths": list(MMD_BANDWIDTHS)}


class DANN(FeatureAlignment):
    """``dann``: a domain classifier behind a gradient reversal layer
    (`diagnosis.losses.DomainAdversary`)."""

    def parameters(self):
        return {**super().parameters(), "domain_hidden": DOMAIN_HIDDEN, "ramp": "2/(1+exp(-10p))-1"}


class SelfTraining(AdaBN):
    """``selftrain``: AdaBN, then fine-tuning on the target windows whose predicted class the
    envelope's lines support (`diagnosis.selftrain`)."""

    source_statistics = False

    def parameters(self):
        return {
            "evidence_false_alarm": self.config.evidence_false_alarm,
            "lr": self.config.tuning_lr,
            "steps": self.config.finetune_steps,
            "source_weight": self.config.finetune_source_weight,
            "batch_norm": "AdaBN statistics of the target (eval mode)",
        }

    def prepare(self, run):
        self.evidence, record = run.line_evidence(run.target_set)
        return {"evidence": record}

    def adapt(self, run, training, meta, source_only):
        return self.adapt_members(run, [training], [meta], [source_only])[0]

    def adapt_members(self, run, trainings, metas, source_onlys):
        results, tuning = [], []  # tuning: (member, its pseudo-labelled windows)
        adapted_members = self.with_target_statistics(run, trainings, metas, source_onlys)
        logs = member_logs(run.log, len(metas))
        for k, ((adapted, _), marked) in enumerate(zip(adapted_members, logs, strict=True)):
            predicted = adapted.predict_proba(run.target_set, device=run.device).argmax(axis=1)
            kept = physics_pseudo_labels(predicted, self.evidence, adapted.label_names)
            counts = {
                name: int(np.count_nonzero(predicted[kept] == c))
                for c, name in enumerate(adapted.label_names)
            }
            marked(f"selftrain: {kept.size} of {len(run.target_set)} target windows kept, {counts}")
            results.append((adapted, {"kept_windows": int(kept.size), "kept_per_class": counts}))
            if kept.size == 0:
                marked("selftrain: no window's prediction has the envelope's support: AdaBN alone")
            else:
                tuning.append((k, pseudo_labelled(run.target_set, kept, predicted[kept])))
        if tuning:
            tuned = run.tune_members(
                [results[k][0].model for k, _ in tuning],
                [windows for _, windows in tuning],
                [trainings[k] for k, _ in tuning],
            )
            for (k, _), (model, history) in zip(tuning, tuned, strict=True):
                results[k] = (
                    NeuralClassifier(metas[k], model),
                    {**results[k][1], "history": history},
                )
        return results


class FineTuning(TransferMethod):
    """``finetune``: the source-only model fine-tuned on `target_labels` labelled target
    windows per class from whole recordings held out of the test set (`diagnosis.finetune`)."""

    unsupervised = False
    protocol = (
        "labelled target windows drawn from whole recordings held out of the test set; the "
        "test set is every window of the other recordings"
    )

    def check(self):
        if self.config.target_labels is None or self.config.target_labels < 1:
            raise ValueError(
                "method 'finetune' needs --target-labels K >= 1 (labelled target windows "
                f"per class), got {self.config.target_labels}"
            )

    def parameters(self):
        return {
            "target_labels": self.config.target_labels,
            "lr": self.config.tuning_lr,
            "steps": self.config.finetune_steps,
            "batch": "class-balanced labelled target windows + source windows, "
            f"{self.config.training.batch_size} each",
            "source_weight": self.config.finetune_source_weight,
            "offsets": f"window // {FINETUNE_OFFSETS}",
            "batch_norm": "source statistics (eval mode)",
            "label_recordings": self.config.label_recordings,
            "label_seed": self.config.label_draw_seed,
        }

    def hold_out(self, run):
        unlabelled = unlabelled_windows(run.target_set)
        if unlabelled:
            raise ValueError(
                f"{run.target_set.path}: method 'finetune' learns from labelled target "
                f"windows; {unlabelled} are unlabelled: use an unsupervised method (e.g. "
                f"{TransferConfig.method})"
            )
        self.labelled, held_out, held_recordings = finetune_split(
            run.target_set,
            target_recordings(run.target_set.path, run.target_set.metadata),
            run.to_model,
            self.config.target_labels,
            self.config.label_draw_seed,
            spread=self.config.label_recordings == "spread",
        )
        return held_out, {"held_recordings": held_recordings, "held_samples": held_out.tolist()}

    def adapt(self, run, training, meta, source_only):
        return self.adapt_members(run, [training], [meta], [source_only])[0]

    def adapt_members(self, run, trainings, metas, source_onlys):
        windows = offset_windows(run.target_set, self.labelled, run.to_model)
        run.log(
            f"fine-tuning on {self.labelled.size} labelled target windows ({len(windows)} with "
            f"offsets), {self.config.finetune_steps} steps, lr {self.config.tuning_lr:g}"
        )
        tuned = run.tune_members(
            [copy.deepcopy(source_only.model) for source_only in source_onlys],
            [windows] * len(metas),
            trainings,
        )
        record = {
            "training_windows": len(windows),
            "labelled_windows": [
                {"sample": int(run.target_set.samples[i]), "start": int(run.target_set.starts[i])}
                for i in self.labelled
            ],
        }
        return [
            (NeuralClassifier(meta, model), {"history": history, **record})
            for meta, (model, history) in zip(metas, tuned, strict=True)
        ]


TRANSFER_METHODS: dict[str, type[TransferMethod]] = {
    "none": SourceOnly,
    "adabn": AdaBN,
    "coral": Coral,
    "mmd": MMD,
    "dann": DANN,
    "selftrain": SelfTraining,
    "finetune": FineTuning,
}
"""Method name -> its `TransferMethod`, in the order the command line lists them."""


def label_mapping(source_labels, target_labels, target: Path) -> np.ndarray:
    """int64 [len(target_labels)]: each target class's index among the source classes (-1 when
    the source lacks it). Raises ValueError, naming the files' classes, when none is shared."""
    mapping = np.array(
        [source_labels.index(name) if name in source_labels else -1 for name in target_labels],
        dtype=np.int64,
    )
    if not (mapping >= 0).any():
        raise ValueError(
            f"{target}: no class in common with the source (source: {', '.join(source_labels)}; "
            f"target: {', '.join(target_labels)})"
        )
    return mapping


def _common_channels(source: Dataset, target: Dataset, target_path: Path, config: TrainConfig):
    """The channels of the training: `config.channels`, else those both files have, in the
    source's order. Raises ValueError naming the target file when they share none."""
    if config.channels is not None:
        return config.channels
    common = [name for name in source.channels if name in target.channels]
    if not common:
        raise ValueError(
            f"{target_path}: no channel in common with the source (source: "
            f"{', '.join(source.channels)}; target: {', '.join(target.channels)}); pick "
            "--channels"
        )
    return common


def _check_inputs(source: Path, target: Path, out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ValueError(f"out {str(out)!r} is a file, not a run directory")
    for option, path in (("--source", source), ("--target", target)):
        if not path.is_file():
            raise FileNotFoundError(f"{option} {path}: no such dataset file")
    if World.from_env().size > 1:
        raise ValueError("transfer runs in one process, not under torchrun")


def background_samples(source_meta: Dataset, target: Path) -> np.ndarray:
    """The target samples that the healthy-baseline source file (metadata `source_meta`) is
    built on (`datagen.baseline`, its `BASELINE_ATTR` record) where `target` is that very file
    (same sha256); empty otherwise."""
    return built_on([baseline_samples(source_meta.attrs)], target)


def _target_samples(target_meta: Dataset, excluded: np.ndarray) -> np.ndarray | None:
    """Every sample of the target (metadata `target_meta`) but `excluded` (None: all)."""
    if not excluded.size:
        return None
    return np.setdiff1d(np.arange(target_meta.shape[0]), excluded)


def transfer(
    source: str | Path,
    target: str | Path,
    out: str | Path,
    config: TransferConfig,
    log: Log = log_to_stderr,
    groups: GroupTable | None = None,
    other_bearing: bool = False,
) -> dict:
    """Train on `source`, adapt by `config.method`, score on `target` and write the run
    directory `out` (module docstring): what ``diagnosis transfer`` runs.

    Parameters
    ----------
    source, target
        The labelled source file (simulated) and the target file (real), classes matched by
        name.
    out
        The run directory: ``model.pt``, ``metrics.json``, ``confusion.png``,
        ``embedding.png``.
    config
        The method and the source training (`TransferConfig`).
    log
        Where the progress lines go.
    groups
        A table of the target's recordings (`diagnosis.groups.read_groups`): the report then
        has ``by_group``.
    other_bearing
        Whether a target of another bearing than the source's is scored (with a warning)
        rather than refused (`diagnosis.metadata.bearing_warning`).

    Returns
    -------
    dict
        The metrics written to ``metrics.json``: ``report``, the evaluation report on the
        target's test windows (`diagnosis.evaluation.evaluate`'s keys), and
        ``source_only_balanced_accuracy`` (and ``_accuracy``, ``_macro_f1``; the whole report
        as ``source_only_report``), the model before adaptation, beside the method, split and
        window records; both reports' classes called by `config.decision`, and with the
        ``lines`` decision ``decision`` (its record, also in the checkpoint's ``transfer``)
        and ``network_report`` (the adapted model's report under the ``network`` decision).

    Raises
    ------
    ValueError
        (FileNotFoundError for a missing file) naming the file or option, before anything is
        written.

    References
    ----------
    The methods' papers: those of `TransferConfig`.
    """
    source, target, out = Path(source), Path(target), Path(out)
    _check_inputs(source, target, out)
    method = config.transfer_method
    source_meta, target_meta = read_metadata(source), read_metadata(target)
    if config.speed == "recording":
        target_meta = recording_speeds(target, target_meta, log)
    target_groups = None if groups is None else recording_groups(groups, target, target_meta)
    channels = _common_channels(source_meta, target_meta, target, config.training)
    given = replace(config.training, channels=channels)
    # the source is the training file
    training, window_record = resolve_windows(given, source, source_meta)
    device = resolve_device(training.device)
    train_samples, val_samples = split_samples(source, training, source_meta)
    check_split_classes(source, train_samples, val_samples, log, source_meta)
    train_set = window_dataset(source, training, train_samples, source_meta)
    val_set = window_dataset(source, training, val_samples, source_meta)
    mismatch = bearing_mismatch(
        f"the model of --source {source}",
        bearing_record(source_meta.bearing),
        train_set.fs,
        target,
        target_meta,
    )
    warnings = [
        bearing_warning(mismatch, other_bearing),
        missing_band(target, target_meta.fs, train_set.fs),
    ]
    background = background_samples(source_meta, target)
    same = file_sha256(source) == file_sha256(target)  # else its training windows are scored
    trained_on = train_samples if same else np.array([], dtype=np.int64)
    target_set = WindowDataset(
        target,
        samples=_target_samples(target_meta, np.union1d(background, trained_on)),
        meta=target_meta,
        **train_set.input_config,
    )
    check_memory(NeuralClassifier, training, [train_set, val_set, target_set], config.members)
    for warning in warnings:
        if warning is not None:
            log(warning)
    if background.size:
        log(
            f"{target.name}: samples {', '.join(map(str, background))} are the real healthy "
            f"segments {source.name} is built on: kept out of adaptation and test"
        )
    if trained_on.size:
        log(
            f"warning: {target} is the source file: its {trained_on.size} training samples "
            f"({len(train_set)} windows) kept out of adaptation and test, its "
            f"{val_samples.size} validation samples scored"
        )
    if unlabelled_windows(target_set):  # refused now, not after the training
        refuse_unlabelled_groups(target, groups)
    to_model = label_mapping(train_set.label_names, target_set.label_names, target)
    if method.unsupervised and len(target_set) < 2:
        raise ValueError(f"{target}: method {config.method!r} needs at least 2 target windows")
    run = TransferRun(
        config,
        train_set,
        val_set,
        target_set,
        window_record["rpm"],
        to_model,
        device,
        log,
    )
    held_out, held_record = method.hold_out(run)
    test_samples = np.setdiff1d(np.unique(target_set.samples), held_out)
    if test_samples.size == 0:
        raise ValueError(f"{target}: no target windows left to test on")
    test_set = WindowDataset(
        target, samples=test_samples, meta=target_meta, **train_set.input_config
    )
    untested = [
        name
        for k, name in enumerate(target_set.label_names)
        if (target_set.labels == k).any() and not (test_set.labels == k).any()
    ]
    if untested:
        log(f"warning: no test windows of {', '.join(untested)} (all its recordings are held)")
    meta = training_meta(NeuralClassifier, training, given, train_set, source, source_meta)
    decision, decision_record = _decision(run, test_set)  # refused now, not after the training
    log(
        f"transfer {config.method}: {training.model} on {source.name} ({len(train_set)} "
        f"training, {len(val_set)} validation windows) -> {target.name} ({len(test_set)} test "
        f"windows), {window_text(window_record)}, input {training.input} "
        f"{list(train_set.item_shape)}, device {device}{thread_text()}"
    )

    prepared_record = method.prepare(run)
    trainings = [replace(training, seed=training.seed + k) for k in range(config.members)]
    metas = [{**meta, "training": {**meta["training"], "seed": t.seed}} for t in trainings]
    source_onlys = run.fit_members(metas)  # at once (diagnosis.stacking)
    adapted = method.adapt_members(run, trainings, metas, source_onlys)
    runs = [(source_only, *rest) for source_only, rest in zip(source_onlys, adapted, strict=True)]
    if config.members == 1:
        ((source_only, adapted, adaptation),) = runs
    else:
        log(f"seed ensemble: the {config.members} models at seeds {training.seed}.. averaged")
        source_only = ensemble_checkpoint([run[0] for run in runs])
        unadapted = all(run[1] is run[0] for run in runs)
        adapted = source_only if unadapted else ensemble_checkpoint([r[1] for r in runs])
        adaptation = {"members": [run[2] for run in runs]}
        source_only.history_ = [run[0].history_ for run in runs]
        source_only.best_epoch_ = [run[0].best_epoch_ for run in runs]
    adaptation.update(held_record)
    adaptation.update(prepared_record)

    proba = adapted.predict_proba(test_set, device=device)
    report = _report(test_set, proba, adapted, target_groups, decision)
    source_only_report = (
        report
        if adapted is source_only
        else _report(
            test_set,
            source_only.predict_proba(test_set, device=device),
            source_only,
            target_groups,
            decision,
        )
    )
    record = {
        "method": config.method,
        "parameters": method.parameters(),
        "protocol": method.protocol,
        "target": data_fingerprint(target, target_meta),
    }
    if config.speed != TransferConfig.speed:
        record["speed"] = config.speed
    other = {}  # the network's decision beside another's: both of the same models
    if decision is not NETWORK_DECISION:
        record["decision"] = decision_record
        network = _report(test_set, proba, adapted, target_groups, NETWORK_DECISION)
        other["network_report"] = network
        log(_changed_text(report, network, decision.name))
    metrics = {
        **record,
        "model": training.model,
        "training": given.to_dict(),
        "windows": window_record,
        "torch_threads": torch.get_num_threads(),
        "source": {
            "history": source_only.history_,
            "best_epoch": source_only.best_epoch_,
            "train_samples": train_samples.tolist(),
            "validation_samples": val_samples.tolist(),
            "train_windows": len(train_set),
            "validation_windows": len(val_set),
        },
        "labels": {
            "common": [n for n in target_set.label_names if n in train_set.label_names],
            "source_only": [n for n in train_set.label_names if n not in target_set.label_names],
            "target_only": [n for n in target_set.label_names if n not in train_set.label_names],
        },
        "test": {
            "samples": test_samples.tolist(),
            "windows": len(test_set),
            "adaptation_windows": len(target_set) if method.unsupervised else 0,
            "classes_without_windows": untested,
            "background_samples": background.tolist(),
            **({"source_training_samples": trained_on.tolist()} if trained_on.size else {}),
        },
        # null for an unlabelled target (a verdict report has no scores)
        "source_only_balanced_accuracy": source_only_report.get("balanced_accuracy"),
        "source_only_accuracy": source_only_report.get("accuracy"),
        "source_only_macro_f1": source_only_report.get("macro_f1"),
        "source_only_report": source_only_report,
        "groups": None if groups is None else groups.path.name,
        "adaptation": adaptation,
        "report": report,
        **other,
    }

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / METRICS_FILE, metrics)
    title = f"{training.model} {config.method}: {source.name} -> {target.name}"
    if is_scored(report):
        plot_confusion(report, out / CONFUSION_FILE, title=title)
    panels = [("source only (none)", source_only.model, source_only.model)]
    if adapted is not source_only:
        source_view = source_only if method.source_statistics else adapted
        panels.append((f"after {config.method}", source_view.model, adapted.model))
    plot_embedding(panels, val_set, test_set, training.seed, device, out / EMBEDDING_FILE)
    save_checkpoint(out, NeuralClassifier({**adapted.meta, "transfer": record}, adapted.model))
    if is_scored(report):
        log(
            f"target balanced accuracy {report['balanced_accuracy']:.4f}, accuracy "
            f"{report['accuracy']:.4f} (source only: "
            f"{source_only_report['balanced_accuracy']:.4f}, "
            f"{source_only_report['accuracy']:.4f})"
        )
    else:
        log(
            f"target unlabelled: a verdict for each of its {len(report['recordings'])} "
            "recordings, no score"
        )
    return metrics


def _report(test_set: WindowDataset, proba, trained: NeuralClassifier, groups, decision) -> dict:
    """The evaluation report of `trained`'s probabilities `proba` of the target's test windows
    (groups: group name -> recording ids, or None; `window_report`: the verdicts of an
    unlabelled target), classes called by `decision`."""
    return window_report(test_set, proba, trained.label_names, DEFAULT_BANDS, groups, decision)


def _decision(run: TransferRun, test_set: WindowDataset):
    """(the decision of the reports, its record: None for the network's) of `run.config`; the
    ``lines`` decision reads the line evidence of the test windows, before the training (a
    window that cannot resolve the lines is refused then)."""
    if run.config.decision == NETWORK:
        return NETWORK_DECISION, None
    present, evidence = run.line_evidence(test_set)
    return LineDecision(present), {
        "rule": run.config.decision,
        "evidence_false_alarm": evidence["false_alarm"],
        "thresholds": evidence["thresholds"],
        "recording_support": RECORDING_SUPPORT,
    }


def _changed_text(report: dict, network: dict, name: str) -> str:
    """The progress line of a decision beside the network's: both balanced accuracies, per
    window and per recording (of an unlabelled target: the recordings whose verdict differs)."""
    if not is_scored(report):
        changed = sum(
            ours["predicted"] != theirs["predicted"]
            for ours, theirs in zip(report["recordings"], network["recordings"], strict=True)
        )
        return f"decision {name}: {changed} recordings' verdicts other than the network's"
    return (
        f"decision {name}: balanced accuracy {report['balanced_accuracy']:.4f}, the network's "
        f"{network['balanced_accuracy']:.4f} (per recording "
        f"{share_text(report['recordings']['balanced_accuracy'], 4)}, the network's "
        f"{share_text(network['recordings']['balanced_accuracy'], 4)})"
    )
