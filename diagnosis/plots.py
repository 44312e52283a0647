"""The figures of the diagnosis commands, each a PNG written atomically.

- `plot_training_curve`: loss and accuracy per epoch (``training_curve.png`` of train);
- `plot_confusion`: a report's confusion matrix (evaluate --report, ``confusion.png`` of
  transfer);
- `plot_benchmark`: accuracy vs added noise per method (``benchmark.png``);
- `plot_embedding`: a 2-D PCA of the features of source and target windows
  (``embedding.png`` of transfer).
- `plot_recording`: one recording's squared envelope spectrum in orders with the fault
  lines marked, the verdict, the model's class probabilities and the envelope's line
  statistics; `plot_recordings` draws one per recording (``predict --per-recording --plots``).

They draw on a `matplotlib.figure.Figure` of their own (no pyplot: no global figure state,
no backend to select). matplotlib is imported by each function, so that the commands load it
only when they draw.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader, Subset

from datagen.io import atomic_output

from .data import WindowDataset
from .envelope import FAMILIES, aligned_envelope
from .groups import plain_id
from .metrics import RecordingDecisions
from .reports import share_text

EMBEDDING_WINDOWS = 500
"""Windows per domain drawn (seeded) for the embedding plot."""


def _save(fig, path: str | Path) -> None:
    """Write `fig` as a PNG to `path`, atomically."""
    fig.tight_layout()
    with atomic_output(path) as temporary:
        fig.savefig(temporary, format="png", dpi=100)


def plot_training_curve(history: list[dict], best_epoch: int, path: Path, title: str = "") -> None:
    """Loss and accuracy per epoch (training and validation), the best epoch marked.

    Parameters
    ----------
    history
        One dict per epoch (`diagnosis.fitting.fit_network`).
    best_epoch
        The epoch marked.
    path
        The PNG to write.
    title
        The figure's title.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    epochs = [entry["epoch"] for entry in history]
    fig = Figure(figsize=(10, 4))
    loss_ax, accuracy_ax = fig.subplots(1, 2)
    for ax, key, label in (
        (loss_ax, "loss", "cross-entropy"),
        (accuracy_ax, "accuracy", "accuracy"),
    ):
        for side, style in (("train", "-"), ("val", "--")):
            ax.plot(
                epochs, [entry[f"{side}_{key}"] for entry in history], style, marker="o", label=side
            )
        ax.axvline(best_epoch, color="grey", linestyle=":", label=f"best epoch {best_epoch}")
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(label)
        ax.legend()
    accuracy_ax.set_ylim(0, 1.02)
    fig.suptitle(title)
    _save(fig, path)


def plot_confusion(report: dict, path: str | Path, title: str = "") -> None:
    """The confusion matrix of a report: counts, colour = share of the true class.

    Parameters
    ----------
    report
        A `diagnosis.metrics.classification_report`.
    path
        The PNG to write.
    title
        The figure's title (default: the balanced accuracy and the accuracy).
    """
    from matplotlib.figure import Figure

    confusion = np.asarray(report["confusion"], dtype=float)
    totals = confusion.sum(axis=1, keepdims=True)
    shares = np.divide(confusion, totals, out=np.zeros_like(confusion), where=totals > 0)
    size = 1.5 + 0.6 * len(report["labels"])
    fig = Figure(figsize=(size + 1, size))
    ax = fig.subplots()
    image = ax.imshow(shares, cmap="Blues", vmin=0, vmax=1)
    for (row, column), count in np.ndenumerate(confusion):
        colour = "white" if shares[row, column] > 0.5 else "black"
        ax.text(column, row, f"{count:.0f}", ha="center", va="center", color=colour)
    ticks = range(len(report["labels"]))
    ax.set_xticks(ticks, report["labels"], rotation=45, ha="right")
    ax.set_yticks(ticks, report["labels"])
    ax.set_xlabel("predicted")
    ax.set_ylabel("true")
    balanced = share_text(report["balanced_accuracy"])
    ax.set_title(title or f"balanced accuracy {balanced}, accuracy {report['accuracy']:.3f}")
    fig.colorbar(image, ax=ax, label="share of the true class")
    _save(fig, path)


def plot_benchmark(rows: list[dict], path: Path, clean: str, title: str = "") -> None:
    """Accuracy vs added SNR per method (solid), the clean accuracy as a dashed line of the
    same colour.

    Parameters
    ----------
    rows
        The benchmark's rows (`diagnosis.benchmark.benchmark`): method, snr_db, accuracy.
    path
        The PNG to write.
    clean
        The snr_db of the rows of the unchanged test file.
    title
        The figure's title.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4.5))
    ax = fig.subplots()
    for method in dict.fromkeys(row["method"] for row in rows):
        mine = [row for row in rows if row["method"] == method]
        noisy = sorted((row["snr_db"], row["accuracy"]) for row in mine if row["snr_db"] != clean)
        (line,) = ax.plot(*zip(*noisy, strict=True), marker="o", label=method)
        accuracy = next(row["accuracy"] for row in mine if row["snr_db"] == clean)
        ax.axhline(accuracy, color=line.get_color(), linestyle="--", linewidth=0.8)
    ax.set_xlabel("added noise, SNR per channel (dB)")
    ax.set_ylabel("accuracy")
    ax.set_ylim(0, 1.02)
    ax.set_title(title + " (dashed: clean test set)" if title else "dashed: clean test set")
    ax.grid(alpha=0.3)
    ax.legend()
    _save(fig, path)


@torch.no_grad()
def embedding_features(model: nn.Module, dataset, positions: np.ndarray, device) -> np.ndarray:
    """The embedding of some windows of a dataset.

    Parameters
    ----------
    model
        A neural model (`diagnosis.models`), run in eval mode and left on the CPU.
    dataset
        The windows as the model reads them.
    positions
        The windows to embed, positions into `dataset`.
    device
        Where the model runs.

    Returns
    -------
    numpy.ndarray
        ``model.features`` [len(positions), feature_dim], float64.
    """
    model.to(device).eval()
    loader = DataLoader(Subset(dataset, positions.tolist()), batch_size=256)
    features = torch.cat([model.features(x.to(device)).cpu() for x, _ in loader])
    model.cpu()
    return features.double().numpy()


def plot_embedding(
    panels: list[tuple[str, nn.Module, nn.Module]],
    source_set: WindowDataset,
    target_set: WindowDataset,
    seed: int,
    device,
    path: Path,
) -> None:
    """PCA to 2-D of the features of up to EMBEDDING_WINDOWS seeded windows per domain, one
    panel per model pair; colour = class, marker = domain.

    Parameters
    ----------
    panels
        (title, the model of the source windows, the model of the target windows) per panel.
    source_set, target_set
        The windows of either domain.
    seed
        Seeds the draw of the windows (the same in every panel).
    device
        Where the models run.
    path
        The PNG to write.
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from sklearn.decomposition import PCA

    rng = np.random.default_rng(seed)
    domains = []
    for name, marker, dataset in (("source", "o", source_set), ("target", "x", target_set)):
        size = min(EMBEDDING_WINDOWS, len(dataset))
        positions = np.sort(rng.choice(len(dataset), size, replace=False))
        names = np.array(dataset.label_names)[dataset.labels[positions]]
        domains.append((name, marker, dataset, positions, names))
    classes = list(dict.fromkeys([*source_set.label_names, *target_set.label_names]))
    colours = {name: colormaps["tab10"](k % 10) for k, name in enumerate(classes)}
    fig = Figure(figsize=(6 * len(panels), 5))
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, (title, source_model, target_model) in zip(axes[0], panels, strict=True):
        features = [
            embedding_features(model, dataset, positions, device)
            for model, (_, _, dataset, positions, _) in zip(
                (source_model, target_model), domains, strict=True
            )
        ]
        points = PCA(n_components=2, svd_solver="full").fit_transform(np.vstack(features))
        parts = np.split(points, [len(features[0])])
        for part, (_, marker, _, _, names) in zip(parts, domains, strict=True):
            ax.scatter(
                part[:, 0],
                part[:, 1],
                c=[colours[n] for n in names],
                marker=marker,
                s=14,
                alpha=0.6,
                linewidths=1,
            )
        ax.set_title(title)
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
    handles = [Line2D([], [], color=colours[n], marker="s", linestyle="", label=n) for n in classes]
    handles += [
        Line2D([], [], color="black", marker=marker, linestyle="", label=name)
        for name, marker, *_ in domains
    ]
    axes[0][-1].legend(handles=handles, loc="best", fontsize="small")
    _save(fig, path)


FAMILY_COLOURS = {"inner": "tab:red", "outer": "tab:blue", "ball": "tab:green"}


def plot_recording(
    path: str | Path,
    *,
    title: str,
    order_axis: np.ndarray,
    heights: np.ndarray,
    lines: dict[str, list[dict]],
    excluded: list[dict],
    class_names: list[str],
    proba: np.ndarray,
    statistics: np.ndarray,
    thresholds: dict[str, float],
):
    """What a practitioner looks at before trusting a recording's verdict, as a PNG.

    Parameters
    ----------
    path
        The PNG to write.
    title
        The recording, its label where known and the verdict.
    order_axis, heights
        The squared envelope spectrum's orders [n_bins] and the mean over the recording's
        windows of its heights over the local floor [n_bins]
        (`diagnosis.envelope.EnvelopeClassifier.evidence`).
    lines, excluded
        The envelope model's lines per family and the lines it excludes
        (`diagnosis.envelope.fault_lines`): each family's lines drawn in its colour, the
        excluded ones dotted grey.
    class_names, proba
        The model's classes and the recording's mean probability of each.
    statistics, thresholds
        The family statistics T of its windows [M, families] and each family's threshold: the
        bars are the median T / threshold, annotated with the share of windows above it.

    Returns
    -------
    matplotlib.figure.Figure
        The figure written (its first axes hold the spectrum and the marked lines).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 6.5))
    grid = fig.add_gridspec(2, 2, height_ratios=[2.2, 1])
    spectrum = fig.add_subplot(grid[0, :])
    spectrum.plot(order_axis, heights, color="black", linewidth=0.7)
    top = max(float(heights.max()), 1.0)
    for family, family_lines in lines.items():
        for line in family_lines:
            spectrum.axvline(line["order"], color=FAMILY_COLOURS[family], linewidth=0.8, alpha=0.7)
            spectrum.text(
                line["order"],
                top,
                line["name"],
                rotation=90,
                va="top",
                ha="right",
                fontsize=6,
                color=FAMILY_COLOURS[family],
            )
    for line in excluded:
        spectrum.axvline(line["order"], color="grey", linestyle=":", linewidth=0.8)
    spectrum.set_xlim(0.0, float(order_axis[-1]))
    spectrum.set_xlabel("order (multiples of the shaft speed)")
    spectrum.set_ylabel("squared envelope / local floor")
    spectrum.set_title(title)
    handles = [
        spectrum.plot([], [], color=colour, label=family)[0]
        for family, colour in FAMILY_COLOURS.items()
        if family in lines
    ]
    handles += spectrum.plot([], [], color="grey", linestyle=":", label="excluded (collides)")
    spectrum.legend(handles=handles, loc="upper right", fontsize=7)

    probabilities = fig.add_subplot(grid[1, 0])
    probabilities.bar(class_names, proba, color="tab:purple")
    probabilities.set_ylim(0.0, 1.0)
    probabilities.set_ylabel("mean probability")
    probabilities.set_title("the model's classes")

    evidence = fig.add_subplot(grid[1, 1])
    families = list(thresholds)
    limits = np.array([thresholds[family] for family in families])
    ratios = np.median(statistics / limits, axis=0)
    bars = evidence.bar(families, ratios, color=[FAMILY_COLOURS[f] for f in families])
    evidence.axhline(1.0, color="black", linestyle="--", linewidth=0.8)
    for bar, share in zip(bars, (statistics > limits).mean(axis=0), strict=True):
        evidence.annotate(
            f"{100 * share:.0f} % of windows",
            (bar.get_x() + bar.get_width() / 2, bar.get_height()),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    evidence.set_ylabel("median T / threshold")
    evidence.set_title("the envelope's line statistics")
    _save(fig, path)
    return fig


def recording_plot_names(decisions: RecordingDecisions, label_names: list[str]) -> list[str]:
    """The PNG name of each decision: ``recording_<id>.png`` (``sample_<index>.png`` in a
    file without recordings), the label appended where a recording's windows carry several."""
    split = set(decisions.split)
    names = []
    for ident, label in zip(decisions.ids, decisions.labels, strict=True):
        suffix = f"_{label_names[label]}" if plain_id(ident) in split else ""
        names.append(f"{decisions.key}_{plain_id(ident)}{suffix}.png")
    return names


def plot_recordings(
    dataset: WindowDataset,
    decisions: RecordingDecisions,
    model_labels: list[str],
    paths: list[Path],
    verdicts: np.ndarray | None = None,
) -> None:
    """One `plot_recording` per decision of `decisions` (of `dataset`, a model's windows) at
    `paths` (`recording_plot_names`): the envelope analysis of the same windows
    (`diagnosis.envelope.aligned_envelope`, analytic thresholds at its default false-alarm
    probability) beside the model's mean probabilities; the verdict `verdicts` [R] (model
    class indices; None: the highest mean probability). Raises ValueError naming the file
    where the envelope analysis cannot read it (no rpm, a window too short for the lines)."""
    envelope, raw = aligned_envelope(dataset)
    heights, statistics = envelope.evidence(raw)
    config = envelope.config
    verdicts = decisions.proba.argmax(axis=1) if verdicts is None else verdicts
    for r, path in enumerate(paths):
        mine = decisions.members == r
        label = dataset.label_names[decisions.labels[r]]
        plot_recording(
            path,
            title=(
                f"{path.stem}: label {label}, verdict {model_labels[verdicts[r]]} "
                f"({int(mine.sum())} windows, {config['bearing']}, {config['rpm']:.0f} rpm)"
            ),
            order_axis=envelope.order_axis,
            heights=heights[mine].mean(axis=0),
            lines=config["lines"],
            excluded=config["excluded"],
            class_names=list(model_labels),
            proba=decisions.proba[r],
            statistics=statistics[mine],
            thresholds={family: envelope.model[family] for family in FAMILIES},
        )
