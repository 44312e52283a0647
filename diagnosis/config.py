"""The hyper-parameters of training (`TrainConfig`), the names they take and the forms of a
window's length (`windowing`).

`diagnosis.training.train` and `diagnosis.transfer` take a `TrainConfig`; the estimators and
procedures below them (`diagnosis.fitting`, `diagnosis.estimators`, `diagnosis.finetune`) read
its fields. This module imports no estimator or procedure, so that each of them can.
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from numbers import Integral

from .classical import CLASSICAL
from .data import SPLIT_METHODS
from .models import MODELS
from .representations import REPRESENTATIONS, make_representation

ENVELOPE_INPUTS = ("envelope", "order")
"""The inputs that band-pass before their Hilbert envelope (`TrainConfig.band`)."""
ORDER_INPUTS = ("order", "ses")
"""The inputs on an order axis (`max_order`, `order_bins`)."""
NEURAL_INPUT_OPTIONS = ("augment_snr", "band", "max_order", "order_bins", "input_options")
"""`TrainConfig` fields that shape the neural models' input only: a classical model refuses them
set (it reads raw windows), and `diagnosis benchmark` clears them for its classical models."""

METHODS = (*MODELS, *CLASSICAL)
"""Names `TrainConfig.model` accepts: the neural models, then the classical ones."""
DEFAULT_INPUTS = {"resnet1d": "order", "wdcnn": "raw", **dict.fromkeys(CLASSICAL, "raw")}
"""The input of each model where `TrainConfig.input` is None: the ResNet reads the order
spectrum (the sim-to-real recipe that measures best, docs/diagnosis.md); WDCNN raw windows (its
wide first kernel needs >= 256 points, more than the order input's 201 bins); the classical
models compute their own features from raw windows."""
WINDOW_FORMS = "points (4096), seconds (0.34s) or shaft revolutions (10rev)"
"""The forms `TrainConfig.window` and `hop` accept, for error messages."""
MIN_WINDOW = 64
"""Fewest points a window may resolve to: the ResNet's shortest input (its total stride)."""
_WINDOWING = re.compile(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z]*)\s*")
DEVICES = ("cpu", "cuda")
LR_SCHEDULES = ("constant", "cosine")


def windowing(value, name: str = "window") -> tuple[float, str]:
    """(amount, unit) of a window or hop as `TrainConfig` takes it: an int or a string of
    digits, points at the model's rate (unit "points"); "0.34s", seconds ("s"); "10rev", shaft
    revolutions ("rev"). Raises ValueError naming `name` and the accepted forms."""
    if isinstance(value, Integral) and not isinstance(value, bool):
        amount, unit = float(value), "points"
    else:
        match = _WINDOWING.fullmatch(value) if isinstance(value, str) else None
        if match is None:
            raise ValueError(f"{name} {value!r}: give {WINDOW_FORMS}")
        if match[2] not in ("", "s", "rev"):
            raise ValueError(
                f"{name} {value!r}: unit {match[2]!r} is not s or rev; give {WINDOW_FORMS}"
            )
        amount, unit = float(match[1]), match[2] or "points"
    if not (math.isfinite(amount) and amount > 0):
        raise ValueError(f"{name} {value!r} must be > 0")
    if unit == "points" and not amount.is_integer():
        raise ValueError(f"{name} {value!r}: points are whole; give {WINDOW_FORMS}")
    return amount, unit


@dataclass(frozen=True)
class TrainConfig:
    """The hyper-parameters of `train` (and of `diagnosis.transfer`'s source training),
    stored in the checkpoint (``training``) as given; checked when made.

    The defaults are the sim-to-real recipe that measures best (docs/diagnosis.md): a ResNet
    on the order spectrum of 10-revolution windows, 8 epochs, constant lr 1e-3, patience 5.

    Parameters
    ----------
    model : str
        A name of `METHODS`: the neural models ``resnet1d``, ``wdcnn``; the classical ``rf``,
        ``svm`` (which read raw windows).
    input : str or None
        A representation name (``raw``, ``fft``, ``envelope``, ``order``; neural models);
        None: the model's `DEFAULT_INPUTS` entry, filled in.
    channels : list of str or None
        Channel names (None: all of the file's).
    fs : float or None
        The model's sampling rate, Hz, every file's signals resampled to it (None: the
        training file's rate).
    window, hop : int or str
        An int or a string of digits: points at the model's rate; ``"0.34s"``: seconds;
        ``"10rev"``: shaft revolutions at the median rpm of the training file
        (`median_rpm`). Resolved to points once, against the training file
        (`resolve_windows`: round(seconds x fs), round(revolutions x 60 / rpm x fs)); hop
        None: the window.
    epochs : int
        At most this many passes over the training windows.
    batch_size : int
        Windows per step (per process under torchrun).
    lr : float
        Adam's learning rate.
    lr_schedule : str
        ``"constant"`` (lr throughout) or ``"cosine"`` (lr annealed to 0 over the `epochs`,
        step by step).
    patience : int
        Epochs without a lower validation loss before stopping.
    split : str
        ``"random"`` (by sample) or ``"by-condition"``: whole bands of `split_condition` held
        out for validation.
    split_condition : str
        The condition of the by-condition split (``rpm``, ``load_n``, ``recording``, ...).
    split_bins : int
        Its equal-width bands (0: one group per distinct value).
    val_fraction : float
        The share of samples held out for validation.
    seed : int
        Seeds the split, the initial weights, the shuffling and the augmentation noise.
    device : str
        ``"cpu"`` or ``"cuda"``.
    workers : int
        DataLoader worker processes (0: load in the training process).
    augment_snr : list of float or None
        [low, high], dB: every training window (raw input) gets white Gaussian noise at an
        SNR drawn uniformly from that range, anew every epoch (`with_noise`); the validation
        windows are left as they are. None: no augmentation.
    band : list of float or None
        [low, high], Hz: the band-pass before the Hilbert envelope of the envelope and order
        inputs (around the structural resonances the impacts excite); None: the whole band.
    max_order, order_bins : float, int or None
        The order input's highest order (multiples of the shaft speed) and number of bins
        (None: the representation's defaults, order 10 in 201 bins,
        `diagnosis.representations.OrderSpectrum`; a bearing whose fault orders or their
        harmonics lie above order 10 needs a higher max_order).
    input_options : dict or None
        Further parameters of the input representation (`diagnosis.representations`), e.g.
        ``{"whiten": False}`` for ``ses``; checked by the representation.

    Raises
    ------
    ValueError
        Naming the field: an unknown name, a value out of range, an option the model or input
        does not take.

    References
    ----------
    .. [1] I. Loshchilov, F. Hutter, "SGDR: Stochastic Gradient Descent with Warm Restarts",
       ICLR 2017: the cosine schedule (without restarts).
    .. [2] The models and their papers: `diagnosis.models` (WDCNN: Zhang et al., Sensors 17
       (2017) 425; the ResNet: He et al., CVPR 2016, in 1-D as Wang et al., IJCNN 2017).
    """

    model: str = "resnet1d"
    input: str | None = None
    channels: list[str] | None = None
    fs: float | None = None
    window: int | str = "10rev"
    hop: int | str | None = None
    epochs: int = 8
    batch_size: int = 64
    lr: float = 1e-3
    lr_schedule: str = "constant"
    patience: int = 5
    split: str = "random"
    split_condition: str = "rpm"
    split_bins: int = 5
    val_fraction: float = 0.2
    seed: int = 0
    device: str = "cpu"
    workers: int = 0
    augment_snr: list[float] | None = None
    band: list[float] | None = None
    max_order: float | None = None
    order_bins: int | None = None
    input_options: dict | None = None

    def __post_init__(self):
        if self.input is None and self.model in DEFAULT_INPUTS:
            object.__setattr__(self, "input", DEFAULT_INPUTS[self.model])
        for name in ("window", "hop"):
            given = getattr(self, name)
            if given is None and name == "hop":
                continue
            amount, unit = windowing(given, name)
            # "4096" from the command line is 4096
            object.__setattr__(self, name, int(amount) if unit == "points" else given.strip())
        if isinstance(self.window, int) and self.window < MIN_WINDOW:
            raise ValueError(f"window must be >= {MIN_WINDOW} points, got {self.window}")
        choices = {
            "model": METHODS,
            "input": tuple(REPRESENTATIONS),
            "split": SPLIT_METHODS,
            "device": DEVICES,
            "lr_schedule": LR_SCHEDULES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} {getattr(self, name)!r} is not one of {', '.join(allowed)}"
                )
        if self.model in CLASSICAL and self.input != "raw":
            raise ValueError(
                f"input {self.input!r}: the classical classifiers {', '.join(CLASSICAL)} compute "
                "their own "
                "features from raw windows; --input applies to the neural models "
                f"{', '.join(MODELS)}"
            )
        minimum = {"epochs": 1, "batch_size": 2, "patience": 1, "split_bins": 0, "workers": 0}
        for name, least in minimum.items():
            if getattr(self, name) < least:
                raise ValueError(f"{name} must be >= {least}, got {getattr(self, name)}")
        if not self.lr > 0:
            raise ValueError(f"lr must be > 0, got {self.lr}")
        if not 0 < self.val_fraction < 1:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.fs is not None and not self.fs > 0:
            raise ValueError(f"fs must be > 0 Hz, got {self.fs}")
        if self.band is not None and (self.input not in ENVELOPE_INPUTS or self.model in CLASSICAL):
            raise ValueError(
                f"band applies to the neural models' inputs {', '.join(ENVELOPE_INPUTS)}, not to "
                f"model {self.model!r} with input {self.input!r}"
            )
        order_options = [
            name for name in ("max_order", "order_bins") if getattr(self, name) is not None
        ]
        if order_options and (self.input not in ORDER_INPUTS or self.model in CLASSICAL):
            raise ValueError(
                f"{', '.join(order_options)}: options of the neural models' inputs "
                f"{', '.join(ORDER_INPUTS)}, not "
                f"of model {self.model!r} with input {self.input!r}"
            )
        if self.input_options is not None:
            if self.model in CLASSICAL:
                raise ValueError(
                    f"input_options apply to the neural models' inputs, not to model {self.model!r}"
                )
            named = {"band", "max_order", "n_bins"} & set(self.input_options)
            if named:
                raise ValueError(
                    f"input_options {sorted(named)}: set them with band, max_order, order_bins"
                )
        make_representation(self.representation)  # a bad band or order axis fails here
        if self.augment_snr is not None:
            if len(self.augment_snr) != 2 or not self.augment_snr[0] <= self.augment_snr[1]:
                raise ValueError(
                    f"augment_snr must be [low, high] dB with low <= high, got {self.augment_snr}"
                )
            if self.input != "raw" or self.model in CLASSICAL:
                raise ValueError(
                    "augment_snr: noise augmentation applies to the neural models' raw input, "
                    f"not to model {self.model!r} with input {self.input!r}"
                )

    @property
    def representation(self) -> dict:
        """The input representation's config (`diagnosis.representations`)."""
        config = {"name": self.input}
        if self.band is not None:
            config["band"] = list(self.band)
        if self.max_order is not None:
            config["max_order"] = self.max_order
        if self.order_bins is not None:
            config["n_bins"] = self.order_bins
        return {**config, **(self.input_options or {})}

    def to_dict(self) -> dict:
        return asdict(self)
