"""diagnosis.training, .checkpoint, .evaluation and .benchmark: learning on generated data
that holds at unseen speeds, checkpoints, scoring with classes matched by name, the classical
classifiers, the added noise and distributed data parallel on the CPU."""

import json
import os
import socket

import numpy as np
import pytest
import torch
import torch.multiprocessing as mp
from sklearn.metrics import f1_score

from datagen.geometry import bearing
from datagen.io import read_dataset, write_dataset
from diagnosis.benchmark import _method_config, noisy_copy
from diagnosis.checkpoint import (
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
)
from diagnosis.cli import main
from diagnosis.config import NEURAL_INPUT_OPTIONS, TrainConfig
from diagnosis.data import WindowDataset, split
from diagnosis.estimators import NeuralClassifier, classifier_class
from diagnosis.fitting import with_noise
from diagnosis.metadata import FORMAT, FORMAT_VERSION, checkpoint_dict, data_fingerprint
from diagnosis.metrics import classification_report, dataset_report
from diagnosis.models import build_model
from diagnosis.representations import zscore
from diagnosis.training import (
    resolve_device,
    resolve_windows,
    train,
    training_meta,
    window_dataset,
)

from .conftest import CLASSES, REPORT_KEYS, WINDOW

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def quiet(message: str) -> None:
    """A `train` log that drops the progress lines."""


ORDER_CONFIG = TrainConfig(
    model="resnet1d",
    input="order",
    window=WINDOW,
    epochs=10,
    batch_size=16,
    lr=3e-3,
    patience=5,
    split="by-condition",
    split_condition="rpm",
    seed=0,
)


@pytest.fixture(scope="module")
def order_run(train_file, tmp_path_factory):
    """(run directory, metrics) of a ResNet on the order spectrum, validated on held-out
    speed bands."""
    out = tmp_path_factory.mktemp("order") / "run"
    return out, train(train_file, out, ORDER_CONFIG, log=quiet)


def report_on(trained, path, samples=None) -> dict:
    dataset = trained.dataset(path, samples)
    return dataset_report(dataset, trained.predict_proba(dataset), trained.label_names, 3)


# ---- learning --------------------------------------------------------------------------------


@pytest.mark.slow
def test_order_input_learns_fault_classes_that_hold_at_unseen_speeds(
    order_run, train_file, test_file
):
    out, metrics = order_run
    assert sorted(p.name for p in out.iterdir()) == [
        "metrics.json",
        "model.pt",
        "training_curve.png",
    ]
    # validation: whole speed bands the training never saw (chance: 1/3)
    split = metrics["split"]
    rpm = read_dataset(train_file, load_signals=False).conditions["rpm"][0]
    held_out, trained_on = rpm[split["validation_samples"]], rpm[split["train_samples"]]
    assert split["method"] == "by-condition" and len(held_out) >= 9
    assert not np.any((trained_on > held_out.min()) & (trained_on < held_out.max()))
    assert metrics["validation"]["accuracy"] >= 0.9, metrics["history"]
    # the kept weights are the best epoch's: they reproduce its validation loss and accuracy
    best = metrics["history"][metrics["best_epoch"] - 1]
    assert best["val_loss"] == min(entry["val_loss"] for entry in metrics["history"])
    assert metrics["best_epoch"] < metrics["epochs_run"]  # else the check below proves nothing
    assert metrics["validation"]["accuracy"] == pytest.approx(best["val_accuracy"], abs=1e-12)
    trained = load_checkpoint(out)
    validation = trained.dataset(train_file, split["validation_samples"])
    proba = trained.predict_proba(validation)
    loss = -np.mean(np.log(proba[np.arange(len(validation)), validation.labels]))
    assert loss == pytest.approx(best["val_loss"], rel=1e-4)
    # another seed's file at 1850-2100 rpm, above all training speeds: orders do not move.
    # Chance is 1/3; the 90 short training records leave the margin to the CPU's arithmetic:
    # measured 0.9 and more on the project's Xeon, 0.79 on an AMD EPYC (outer-race windows
    # taken for healthy ones), with the same data to the bit.
    report = report_on(trained, test_file)
    assert report["accuracy"] >= 0.75, report["confusion"]
    assert sum(map(sum, report["confusion"])) == 30 * (3600 // WINDOW)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rf", "svm"])
def test_classical_classifiers_beat_chance_on_generated_data(name, train_file, test_file, tmp_path):
    metrics = train(train_file, tmp_path / name, TrainConfig(model=name, window=WINDOW), log=quiet)
    assert sorted(p.name for p in (tmp_path / name).iterdir()) == ["metrics.json", "model.skops"]
    assert metrics["history"] == [] and metrics["validation"]["accuracy"] >= 0.8
    trained = load_checkpoint(tmp_path / name)
    assert trained.kind == "sklearn" and trained.label_names == CLASSES
    assert trained.classes_.tolist() == CLASSES  # the columns of predict_proba
    assert report_on(trained, test_file)["accuracy"] >= 0.8  # chance: 1/3


@pytest.mark.slow
def test_training_is_reproducible_for_a_seed(train_file, tmp_path):
    config = TrainConfig(model="wdcnn", window=WINDOW, epochs=2, batch_size=32, seed=3)
    first = train(train_file, tmp_path / "a", config, log=quiet)
    second = train(train_file, tmp_path / "b", config, log=quiet)
    strip = [{k: v for k, v in entry.items() if k != "seconds"} for entry in first["history"]]
    assert strip == [{k: v for k, v in e.items() if k != "seconds"} for e in second["history"]]
    a, b = (torch.load(tmp_path / run / "model.pt", weights_only=True) for run in "ab")
    for key, value in a["state_dict"].items():
        torch.testing.assert_close(value, b["state_dict"][key], rtol=0, atol=0)


def test_a_classifier_takes_its_hyper_parameters_when_made_and_fits_like_scikit_learn(
    train_file, test_file
):
    train_samples, val_samples = split(train_file, test_fraction=0.2, seed=0)
    for name, epochs in (("rf", 1), ("wdcnn", 2)):
        config = TrainConfig(model=name, window=WINDOW, epochs=epochs, batch_size=32, seed=1)
        kind = classifier_class(name)
        train_set = window_dataset(train_file, config, train_samples)
        meta = training_meta(kind, config, config, train_set, train_file)
        classifier = kind(meta, log=quiet)
        assert classifier.hyper_parameters == config  # from meta, nowhere else
        val_set = window_dataset(train_file, config, val_samples) if name == "wdcnn" else None
        assert classifier.fit(train_set, val_set) is classifier  # rf: no validation windows
        assert list(classifier.classes_) == CLASSES
        proba = classifier.predict_proba(window_dataset(test_file, config))
        assert proba.shape[1] == len(CLASSES) and np.allclose(proba.sum(axis=1), 1)
        assert len(classifier.history_) == (epochs if name == "wdcnn" else 0)
    with pytest.raises(ValueError, match="needs validation windows"):
        classifier_class("wdcnn")(meta).fit(train_set)


@pytest.mark.slow
def test_cosine_schedule_anneals_the_lr_to_zero_and_constant_keeps_it(train_file, tmp_path):
    lrs = {}
    for schedule in ("constant", "cosine"):
        config = TrainConfig(
            model="wdcnn", window=WINDOW, epochs=3, patience=3, lr=2e-3, lr_schedule=schedule
        )
        metrics = train(train_file, tmp_path / schedule, config, log=quiet)
        lrs[schedule] = [entry["lr"] for entry in metrics["history"]]
    assert lrs["constant"] == [2e-3] * 3
    cosine = lrs["cosine"]
    # after epoch e of 3 (steps counted whole): 2e-3 (1 + cos(pi e / 3)) / 2
    np.testing.assert_allclose(cosine, [1.5e-3, 0.5e-3, 0.0], atol=1e-12)


# ---- checkpoints -----------------------------------------------------------------------------


def _plain(value) -> bool:
    """True for what torch.load(weights_only=True) gives back without custom classes."""
    if isinstance(value, dict):
        return all(isinstance(k, str) and _plain(v) for k, v in value.items())
    if isinstance(value, list | tuple):
        return all(_plain(v) for v in value)
    return value is None or isinstance(value, str | int | float | bool | torch.Tensor)


def test_checkpoint_loads_with_weights_only_and_records_its_provenance(order_run, train_file):
    out, metrics = order_run
    content = torch.load(out / "model.pt", weights_only=True)
    assert _plain(content)
    assert content["format"] == FORMAT and content["format_version"] == FORMAT_VERSION
    assert content["model"] == {"name": "resnet1d", "config": content["model"]["config"]}
    assert content["model"]["config"]["in_channels"] == 2
    assert content["model"]["config"]["n_classes"] == 3
    assert content["label_names"] == CLASSES
    assert (
        content["input"]
        == WindowDataset(train_file, window=WINDOW, representation="order").input_config
    )
    assert content["training"] == ORDER_CONFIG.to_dict()
    assert content["data"] == data_fingerprint(train_file)
    assert content["data"]["samples"] == 90 and content["data"]["file"] == "train.h5"


def test_checkpoint_round_trip_gives_identical_predictions(order_run, train_file, test_file):
    out, metrics = order_run
    # the validation report was computed from the in-memory model before it was saved
    samples = metrics["split"]["validation_samples"]
    assert report_on(load_checkpoint(out), train_file, samples) == metrics["validation"]
    # and rebuilding by hand from the plain dict gives the same outputs
    trained = load_checkpoint(out / "model.pt")
    content = torch.load(out / "model.pt", weights_only=True)
    model = build_model(content["model"]["name"], content["model"]["config"])
    model.load_state_dict(content["state_dict"])
    dataset = trained.dataset(test_file)
    x = torch.stack([dataset[i][0] for i in range(len(dataset))])
    with torch.no_grad():
        expected = torch.softmax(model.eval()(x), dim=1).double().numpy()
    proba = trained.predict_proba(dataset, batch_size=len(dataset))  # one batch, as above
    np.testing.assert_array_equal(proba, expected)
    np.testing.assert_allclose(trained.predict_proba(dataset, batch_size=7), expected, atol=1e-6)


def test_a_model_file_of_another_format_or_version_is_refused(order_run, tmp_path):
    out, _ = order_run
    content = torch.load(out / "model.pt", weights_only=True)
    for change, message in [
        ({"format_version": FORMAT_VERSION + 1}, "format_version 2 is not supported"),
        ({"format": "someone-else"}, "format 'someone-else' is not"),
    ]:
        path = tmp_path / "other.pt"
        torch.save({**content, **change}, path)
        with pytest.raises(CheckpointError, match=message):
            load_checkpoint(path)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="not a bearingsim-diagnosis-model file"):
        load_checkpoint(tmp_path / "junk.pt")
    with pytest.raises(CheckpointError, match="no model.pt or model.skops"):
        load_checkpoint(tmp_path)
    with pytest.raises(FileNotFoundError, match="no such run directory"):
        load_checkpoint(tmp_path / "missing")


def test_save_checkpoint_writes_plain_metadata_with_the_weights(tmp_path, train_file):
    model = build_model("wdcnn", {"in_channels": 2, "n_classes": 3}, seed=1).eval()
    meta = checkpoint_dict(
        model_name="wdcnn",
        model_config=model.config,
        label_names=CLASSES,
        input_config=WindowDataset(train_file).input_config,
        training={"seed": 1},
        data=data_fingerprint(train_file),
    )
    (tmp_path / "model.skops").write_bytes(b"a classical classifier trained here before")
    path = save_checkpoint(tmp_path, NeuralClassifier(meta, model))
    assert not (tmp_path / "model.skops").exists()  # the directory now loads as this model
    loaded = load_checkpoint(tmp_path)
    assert path.name == "model.pt" and loaded.meta == meta and loaded.name == "wdcnn"
    x = torch.randn(4, 2, 2048, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        torch.testing.assert_close(loaded.model(x), model(x), rtol=0, atol=0)


# ---- scoring ---------------------------------------------------------------------------------


def test_report_of_a_known_case():
    true = np.array([0, 0, 0, 1, 1, 2, 2, 2])
    predicted = np.array([0, 0, 1, 1, 1, 2, 0, 2])
    report = classification_report(true, CLASSES, predicted, CLASSES)
    assert list(report) == REPORT_KEYS
    assert report["labels"] == CLASSES
    assert report["confusion"] == [[2, 1, 0], [0, 2, 0], [1, 0, 2]]
    assert report["accuracy"] == 6 / 8
    assert report["balanced_accuracy"] == pytest.approx((2 / 3 + 1 + 2 / 3) / 3)
    assert report["false_alarm_rate"] == pytest.approx(1 / 3)  # 1 of 3 healthy windows
    healthy = report["per_class"]["healthy"]
    assert healthy["precision"] == 2 / 3 and healthy["recall"] == 2 / 3 and healthy["support"] == 3
    assert report["per_class"]["inner"]["precision"] == 2 / 3
    assert report["per_class"]["inner"]["recall"] == 1.0
    assert report["macro_f1"] == pytest.approx(f1_score(true, predicted, average="macro"))
    assert report["by_condition"] == {}


def test_classes_are_matched_by_name_and_absent_ones_are_reported():
    # the file lists its classes in another order, lacks "inner" and has "ball", which the
    # model does not know
    data_labels = ["outer", "ball", "healthy"]
    true = np.array([0, 0, 1, 2, 2])  # outer, outer, ball, healthy, healthy
    predicted = np.array([2, 1, 0, 0, 2])  # outer, inner, healthy, healthy, outer
    report = classification_report(true, data_labels, predicted, CLASSES)
    assert report["labels"] == ["healthy", "inner", "outer", "ball"]
    assert report["confusion"] == [[1, 0, 1, 0], [0, 0, 0, 0], [0, 1, 1, 0], [1, 0, 0, 0]]
    assert report["accuracy"] == 2 / 5  # predicting the absent "inner" is an error
    inner = report["per_class"]["inner"]
    assert inner == {
        "precision": 0.0,
        "recall": None,
        "f1": 0.0,
        "support": 0,
        "predicted": 1,
        "absent": True,
        "in_model": True,
    }
    ball = report["per_class"]["ball"]
    assert ball["in_model"] is False and ball["recall"] == 0.0 and ball["precision"] is None
    # macro-F1 over the classes present: healthy 0.5, outer 0.5, ball 0
    assert report["macro_f1"] == pytest.approx(1 / 3)


def test_accuracy_by_condition_bands_is_nan_safe():
    true = np.zeros(6, dtype=int)
    predicted = np.array([0, 0, 1, 0, 1, 1])
    conditions = {
        "rpm": np.array([1000.0, 1100.0, 1200.0, 1800.0, 1900.0, 2000.0]),
        "snr_db": np.array([np.nan, np.nan, 10.0, 10.0, 10.0, np.nan]),
        "load_n": np.full(6, np.nan),
        "clearance": np.ones(6),  # not a reported condition
    }
    units = {"rpm": "rpm", "snr_db": "dB", "load_n": "N"}
    report = classification_report(true, CLASSES, predicted, CLASSES, conditions, units, bands=2)
    by = report["by_condition"]
    assert list(by) == ["rpm", "load_n", "snr_db"]
    assert by["rpm"] == {
        "units": "rpm",
        "bands": [
            {"low": 1000.0, "high": 1500.0, "windows": 3, "accuracy": 2 / 3},
            {"low": 1500.0, "high": 2000.0, "windows": 3, "accuracy": 1 / 3},
        ],
    }
    assert by["snr_db"]["bands"] == [
        {"low": 10.0, "high": 10.0, "windows": 3, "accuracy": 1 / 3},
        {"low": None, "high": None, "windows": 3, "accuracy": 2 / 3},
    ]
    assert by["load_n"]["bands"] == [{"low": None, "high": None, "windows": 6, "accuracy": 0.5}]


# ---- configuration, devices, noise -----------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"model": "knn"}, "model 'knn' is not one of wdcnn, resnet1d, rf, svm"),
        ({"input": "wavelet"}, "input 'wavelet' is not one of raw, fft, envelope, order"),
        ({"model": "rf", "input": "order"}, "classifiers rf, svm compute their own features"),
        ({"epochs": 0}, "epochs must be >= 1"),
        ({"lr": 0.0}, "lr must be > 0"),
        ({"val_fraction": 0.0}, r"val_fraction must be in \(0, 1\), got 0.0"),
        ({"val_fraction": 1.0}, r"val_fraction must be in \(0, 1\)"),
        ({"device": "tpu"}, "device 'tpu' is not one of cpu, cuda"),
        ({"lr_schedule": "step"}, "lr_schedule 'step' is not one of constant, cosine"),
        ({"fs": 0.0}, "fs must be > 0 Hz"),
        ({"augment_snr": [5.0, -5.0]}, r"augment_snr must be \[low, high\] dB"),
        ({"augment_snr": [-5.0, 5.0], "input": "order"}, "applies to the neural models' raw"),
        (
            {"band": [500.0, 4000.0], "input": "raw"},
            "band applies to the neural models' inputs envelope, order",
        ),
        ({"band": [4000.0, 500.0], "input": "order"}, r"band must be \(low, high\) Hz"),
        (
            {"max_order": 20.0, "input": "envelope"},
            "max_order: options of the .* inputs order, ses",
        ),
        ({"order_bins": 401, "model": "rf"}, "order_bins: options of the neural models' input"),
        ({"max_order": 0.0, "input": "order"}, "order: max_order must be > 0"),
        ({"order_bins": 1, "input": "order"}, "order: n_bins must be an integer >= 2"),
        ({"window": "10min"}, r"window '10min': unit 'min' is not s or rev; give points \(4096\)"),
        ({"window": "0rev"}, "window '0rev' must be > 0"),
        ({"hop": "-0.1s"}, "hop '-0.1s' must be > 0"),
        ({"window": "4096.5"}, r"window '4096.5': points are whole; give points \(4096\)"),
        ({"window": 4096.0}, r"window 4096.0: give points \(4096\), seconds \(0.34s\) or shaft"),
        ({"window": 32}, "window must be >= 64 points, got 32"),
    ],
)
def test_train_config_names_the_bad_field(change, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(**change)


def test_a_band_reaches_the_representation_and_the_checkpoint_input(train_file):
    """--band: the order input of the training windows is band-passed (it differs from the
    whole-band one) and the band is part of the input config a checkpoint stores."""
    whole = TrainConfig(input="order", window=WINDOW)
    banded = TrainConfig(input="order", window=WINDOW, band=[1000.0, 4000.0])
    assert banded.representation == {"name": "order", "band": [1000.0, 4000.0]}
    samples = np.arange(3)
    plain = window_dataset(train_file, whole, samples)
    passed = window_dataset(train_file, banded, samples)
    assert passed.input_config["representation"]["band"] == [1000.0, 4000.0]
    assert passed.item_shape == plain.item_shape
    assert not np.allclose(passed[0][0].numpy(), plain[0][0].numpy())


def test_a_longer_order_axis_extends_the_default_one_without_moving_a_bin(train_file):
    """max_order 20 with 401 bins keeps the default's spacing (0.05 orders), so its first 201
    bins are the default axis's bins, value for value; the checkpoint input records both."""
    samples = np.arange(3)
    default = window_dataset(train_file, TrainConfig(input="order", window=WINDOW), samples)
    longer_config = TrainConfig(input="order", window=WINDOW, max_order=20.0, order_bins=401)
    longer = window_dataset(train_file, longer_config, samples)
    stored = longer.input_config["representation"]
    assert (stored["name"], stored["max_order"], stored["n_bins"]) == ("order", 20.0, 401)
    assert default.item_shape[-1] == 201 and longer.item_shape[-1] == 401
    for index in range(len(default)):
        np.testing.assert_allclose(
            longer[index][0].numpy()[:, :201], default[index][0].numpy(), atol=1e-4
        )


NEURAL_INPUT_VALUES = {
    "augment_snr": [0.0, 10.0],
    "band": [1000.0, 4000.0],
    "max_order": 20.0,
    "order_bins": 401,
    "input_options": {"whiten": False},
}
"""A valid value of each neural-only input option (valid for a ResNet on the matching input)."""


@pytest.mark.parametrize(("option", "value"), NEURAL_INPUT_VALUES.items())
def test_a_classical_classifier_refuses_every_neural_input_option(option, value):
    with pytest.raises(ValueError, match=option):
        TrainConfig(model="rf", **{option: value})
    inputs = {"augment_snr": "raw", "input_options": "ses"}
    TrainConfig(model="resnet1d", input=inputs.get(option, "order"), **{option: value})


def test_the_neural_input_options_are_the_ones_tested():
    assert set(NEURAL_INPUT_OPTIONS) == set(NEURAL_INPUT_VALUES)


def test_a_benchmark_gives_the_classical_classifiers_raw_windows_without_the_neural_input_options():
    """One set of options for every method of `diagnosis benchmark`: the classical classifiers
    drop the order input's band and axis (invalid for them), the neural models keep them."""
    base = TrainConfig(
        model="resnet1d", input="order", band=[1000.0, 4000.0], max_order=20.0, order_bins=401
    )
    rf = _method_config(base, "rf")
    assert (rf.model, rf.input, rf.band, rf.max_order, rf.order_bins) == (
        "rf",
        "raw",
        None,
        None,
        None,
    )
    assert _method_config(base, "wdcnn").representation == base.representation


@pytest.mark.slow
def test_noise_augmentation_has_the_drawn_snr_and_keeps_windows_z_scored():
    """with_noise: SNR of the added noise within the range (window power 1), the result
    z-scored again, the same draw for the same generator seed and a new one on the next call."""
    x = torch.from_numpy(zscore(np.random.default_rng(0).standard_normal((400, 2, 8192))))
    generator = torch.Generator().manual_seed(0)
    noisy = with_noise(x, (-5.0, 5.0), generator)
    assert torch.allclose(noisy.mean(-1), torch.zeros(400, 2, dtype=x.dtype), atol=1e-9)
    assert torch.allclose(noisy.std(-1, correction=0), torch.ones(400, 2, dtype=x.dtype))
    # noisy = (x + n) / sqrt(1 + p_n), so the correlation with x gives the noise power p_n
    noise_power = 1 / (noisy * x).mean(-1) ** 2 - 1
    snr = -10 * torch.log10(noise_power)
    assert -6 < snr.min() < -4 and 4 < snr.max() < 6  # estimates: +/- 0.5 dB
    # one draw per window: channel estimates agree (independent draws: 3.3 dB apart on average)
    assert (snr[:, 0] - snr[:, 1]).abs().mean() < 0.3
    again = with_noise(x, (-5.0, 5.0), torch.Generator().manual_seed(0))
    assert torch.equal(noisy, again)
    assert not torch.equal(noisy, with_noise(x, (-5.0, 5.0), generator))


def test_wdcnn_on_an_input_shorter_than_its_minimum_is_refused(train_file, tmp_path):
    config = TrainConfig(model="wdcnn", input="order", window=WINDOW)
    with pytest.raises(ValueError, match=r"'wdcnn' with input 'order' .*201 points.*minimum 256"):
        train(train_file, tmp_path / "run", config, log=quiet)
    assert not (tmp_path / "run").exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error without CUDA")
def test_cuda_without_a_gpu_is_a_clear_error():
    with pytest.raises(ValueError, match="CUDA is not available.*allowed here: cpu"):
        resolve_device("cuda")


def test_noisy_copy_adds_noise_at_the_level_and_keeps_the_rest(test_file, tmp_path):
    clean = read_dataset(test_file)
    noisy = read_dataset(noisy_copy(test_file, tmp_path / "noisy.h5", -5.0, seed=4))
    noise = noisy.signals.astype(float) - clean.signals
    snr = 10 * np.log10(np.mean(clean.signals.astype(float) ** 2, -1) / np.mean(noise**2, -1))
    np.testing.assert_allclose(snr, -5.0, atol=1e-3)  # per sample and channel
    np.testing.assert_array_equal(noisy.labels, clean.labels)
    assert noisy.label_names == clean.label_names and noisy.config == clean.config
    np.testing.assert_array_equal(noisy.conditions["rpm"][0], clean.conditions["rpm"][0])
    assert noisy.attrs["added_snr_db"] == -5.0
    again = read_dataset(noisy_copy(test_file, tmp_path / "again.h5", -5.0, seed=4))
    np.testing.assert_array_equal(again.signals, noisy.signals)


# ---- windows in seconds and shaft revolutions -------------------------------------------------


ORDER_OUTER, ORDER_INNER = 3.58, 5.42
"""Fault orders of the synthetic records (CWRU's 6205 BPFO and BPFI)."""


def rig_file(path, fs: float, rpm, labels, duration: float = 0.5, rpm_condition: bool = True):
    """One channel of band-limited records at `fs` Hz: a 2 kHz carrier amplitude-modulated at
    the fault order of the label (0 healthy: none, 1 outer, 2 inner) and a 1x shaft line, a
    function of time only, so files at several rates hold the same records."""
    rpm, labels = np.asarray(rpm, dtype=float), np.asarray(labels)
    t = np.arange(round(duration * fs)) / fs
    shaft = rpm[:, None] / 60
    order = np.array([0.0, ORDER_OUTER, ORDER_INNER])[labels][:, None]
    modulation = 1 + 0.8 * (order > 0) * np.cos(2 * np.pi * order * shaft * t)
    signals = modulation * np.sin(2 * np.pi * 2000 * t) + 0.3 * np.sin(2 * np.pi * shaft * t)
    conditions = {"rpm": (rpm, "rpm")} if rpm_condition else {}
    write_dataset(
        path,
        signals[:, None, :],
        fs=fs,
        labels=labels,
        label_names=CLASSES,
        channels=["y"],
        conditions=conditions,
        config_toml="",
        bearing=bearing("ER-16K"),
    )
    return path


def test_windows_in_seconds_and_revolutions_resolve_to_points_at_the_model_rate(tmp_path):
    # median 1500 rpm, mean 1833: revolutions are sized at the median
    path = rig_file(tmp_path / "rig.h5", 12000.0, [1000.0, 3000.0, 1500.0], [0, 1, 2])
    sized, record = resolve_windows(TrainConfig(window="0.3413s"), path)
    assert sized.window == 4096 and sized.hop is None  # today's 4096 points at 12 kHz
    assert record == {
        "window": "0.3413s",
        "hop": None,
        "window_points": 4096,
        "hop_points": 4096,
        "fs": 12000.0,
        "rpm": None,
    }
    sized, record = resolve_windows(TrainConfig(window="3rev", hop="0.5rev"), path)
    # 3 revolutions at 1500 rpm: 0.12 s, 1440 points; half a revolution, 240
    assert (sized.window, sized.hop, record["rpm"]) == (1440, 240, 1500.0)
    assert (record["window"], record["hop"]) == ("3rev", "0.5rev")
    # at the model's rate, not the file's
    assert resolve_windows(TrainConfig(window="3rev", fs=48000.0), path)[0].window == 5760
    # points as a string (the command line's) are points
    assert TrainConfig(window="4096") == TrainConfig(window=4096)
    assert resolve_windows(TrainConfig(window="1024", hop=512), path)[0].window == 1024
    no_rpm = rig_file(tmp_path / "no_rpm.h5", 12000.0, [1500.0], [0], rpm_condition=False)
    with pytest.raises(ValueError, match="no_rpm.h5: hop in shaft revolutions needs .*'rpm'"):
        resolve_windows(TrainConfig(window="0.2s", hop="1rev"), no_rpm)
    assert resolve_windows(TrainConfig(window="0.2s"), no_rpm)[0].window == 2400
    too_short = "rig.h5: window '1rev' is 48 points at 1200 Hz at the median speed 1500 rpm"
    with pytest.raises(ValueError, match=too_short + ", fewer than 64"):
        resolve_windows(TrainConfig(window="1rev", fs=1200.0), path)  # 60 / 1500 * 1200


@pytest.mark.slow
def test_a_10rev_order_model_reads_files_at_other_rates_with_its_stored_window(tmp_path):
    """The order input has n_bins values at any rate; a model trained on "10rev" windows at
    12 kHz keeps their points and rate, so a 48.8 or 64 kHz file of the same records is
    resampled to 12 kHz and read as the training file is: the same windows, the same
    features, the same predictions. Trained at 48.8 or 64 kHz, the window has 48.8/12 or
    64/12 the points and the network the same input."""
    rpm = np.tile([1700.0, 1750.0, 1800.0, 1850.0], 3)  # median 1775
    labels = np.repeat([0, 1, 2], 4)
    files = {
        fs: rig_file(tmp_path / f"rig{fs:g}.h5", fs, rpm, labels) for fs in (12e3, 48.8e3, 64e3)
    }
    config = TrainConfig(epochs=1, batch_size=4, seed=0)  # resnet1d, order, "10rev"
    runs = {}
    for fs, path in files.items():
        metrics = train(path, tmp_path / f"run{fs:g}", config, log=quiet)
        runs[fs] = load_checkpoint(tmp_path / f"run{fs:g}")
        points = round(10 * 60 / 1775 * fs)  # 4056 at 12 kHz, 16496 at 48.8, 21634 at 64
        assert runs[fs].input_config["window"] == points and runs[fs].input_config["fs"] == fs
        assert runs[fs].meta["training"]["window"] == "10rev"  # the spec, for the report
        assert metrics["windows"]["window_points"] == points and metrics["windows"]["rpm"] == 1775
    network = runs[12e3].meta["model"]["config"]  # the same input at every rate
    assert network["input_length"] == 201
    assert all(run.meta["model"]["config"] == network for run in runs.values())
    trained = runs[12e3]
    reference = trained.dataset(files[12e3])
    expected = trained.predict_proba(reference)
    for fs in (48.8e3, 64e3):
        dataset = trained.dataset(files[fs])
        assert (dataset.fs, dataset.window, len(dataset)) == (12e3, 4056, 12)
        assert dataset.item_shape == reference.item_shape == (1, 201)
        for index in (0, 5, 11):  # healthy, outer, inner
            np.testing.assert_allclose(
                10 ** dataset[index][0].numpy(), 10 ** reference[index][0].numpy(), atol=2e-3
            )
        np.testing.assert_allclose(trained.predict_proba(dataset), expected, atol=1e-3)
    # and the 64 kHz model reads the 12 kHz file, upsampled
    assert runs[64e3].dataset(files[12e3]).item_shape == (1, 201)


# ---- distributed data parallel ---------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _torchrun_process(rank: int, world: int, port: int, argv: list[str]) -> None:
    """One process as torchrun starts it: its rank in the environment, then the CLI."""
    os.environ.update(
        RANK=str(rank),
        LOCAL_RANK=str(rank),
        WORLD_SIZE=str(world),
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
    )
    status = main(argv)
    if status:
        raise SystemExit(status)


@pytest.mark.slow
def test_distributed_data_parallel_on_two_cpu_processes(train_file, tmp_path):
    out = tmp_path / "ddp"
    argv = ["train", "--data", str(train_file), "--out", str(out), "--window", str(WINDOW)]
    argv += ["--epochs", "3", "--batch-size", "16", "--lr", "3e-3", "--threads", "1"]
    argv += ["--model", "wdcnn", "--input", "raw"]  # the old defaults, as measured
    # forked, so the processes start without importing torch again (torchrun would)
    mp.start_processes(
        _torchrun_process, args=(2, _free_port(), argv), nprocs=2, start_method="fork"
    )
    assert torch.load(out / "model.pt", weights_only=True)["training"]["batch_size"] == 16
    written = json.loads((out / "metrics.json").read_text())
    assert written["world_size"] == 2 and written["epochs_run"] == 3
    losses = [entry["train_loss"] for entry in written["history"]]
    assert losses[-1] < losses[0]
    # rank 0's weights were saved: they reproduce the validation report
    samples = written["split"]["validation_samples"]
    assert report_on(load_checkpoint(out), train_file, samples) == written["validation"]


def test_the_forward_values_counted_on_the_cpu_are_those_of_the_meta_device(monkeypatch):
    from diagnosis import training

    config = {"in_channels": 2, "n_classes": 4, "input_length": 201}
    state = torch.random.get_rng_state()
    on_cpu = training.forward_values("resnet1d", config, (2, 201))
    assert torch.equal(torch.random.get_rng_state(), state)  # the caller's draws untouched
    monkeypatch.setattr(training, "COUNTED_ON_CPU", 0)
    assert training.forward_values("resnet1d", config, (2, 201)) == on_cpu > 2 * 201
