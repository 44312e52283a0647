"""Download the public real data sets that ``diagnosis import`` reads (``diagnosis fetch``).

Each data set has a registry in ``diagnosis/registry/``: the name and sha256 of every file,
those of the team's development copy. Files are downloaded with pooch into a temporary file
next to their final name and moved there only when their sha256 matches, so a partial or
changed download never carries a final name. A file that is already present is checked and
kept; one whose sha256 differs from the registry's is an error, never used or replaced.
"Resumable" means per file: a rerun after an interruption fetches only the files not yet
verified (each of those from its start; no HTTP range requests).

Sources: ``cwru``, the CWRU Bearing Data Center 12 kHz drive-end set from the public GitHub
copy yyxyz/CaseWesternReserveUniversityData (commit b19e5a7e); ``mfpt``, the MFPT Society
fault files from MathWorks' redistribution mathworks/RollingElementBearingFaultDiagnosis-Data
(CC BY-NC-SA 4.0); ``pu``, a Paderborn (KAt) 6203 subset from ChaoyingYang/SuperGraph (commit
044518ff), whose four ``KATData<k>.mat`` are converted to 12 ``.npy`` recordings and a
``manifest.csv`` (`kat_recordings`): its registry is that manifest, the sha256 those of the
converted files (the source files' are not known).
"""

from __future__ import annotations

import logging
import re
import shlex
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from urllib.parse import quote, urlsplit

import numpy as np
import pooch
import requests

from datagen.io import atomic_output

from .importers import (
    CWRU_CITATION,
    MFPT_CITATION,
    ImportFileError,
    manifest_table,
    read_mat_variable,
)

RETRIES = 2
"""Further tries of a failed download (a network blip) before it is an error."""
REGISTRY = resources.files(__package__) / "registry"
MFPT_LICENCE = (
    "MFPT Society bearing fault data, data by Eric Bechhoefer, redistributed by MathWorks "
    "(github.com/mathworks/RollingElementBearingFaultDiagnosis-Data)\n"
    "Attribution-NonCommercial-ShareAlike 4.0 International (CC BY-NC-SA 4.0)\n"
    "https://creativecommons.org/licenses/by-nc-sa/4.0/\n"
)
KAT_FILE = re.compile(r"^(?P<source>KATData\d+)_label(?P<label>\d+)\.npy$")
"""A converted Paderborn recording: the windows of class `label` of ``<source>.mat``."""


@dataclass(frozen=True)
class DataSet:
    """A public data set: what it is, where its files are, their registry, what reads them.

    A file's URL is `base_url` + its registry name (URL-encoded). `licence`, where given, is
    printed and written to ``license.txt``; `notice` (citation) is printed. `import_source`
    and `import_file` (a file of the directory, or the directory itself) make the
    ``diagnosis import`` command that reads the fetched directory. `converted`: the registry
    is a manifest of files converted from the downloads (`kat_recordings`)."""

    description: str
    notice: str
    base_url: str
    registry: Traversable | Path
    import_source: str
    import_file: str = ""
    licence: str = ""
    converted: bool = False


DATASETS = {
    "cwru": DataSet(
        description="CWRU 12 kHz drive-end set (40 fault files, normal_0_97.mat) from the "
        "GitHub copy yyxyz/CaseWesternReserveUniversityData, commit b19e5a7e",
        notice=f"cite: {CWRU_CITATION}",
        base_url="https://github.com/yyxyz/CaseWesternReserveUniversityData/raw/b19e5a7e/",
        registry=REGISTRY / "cwru.txt",
        import_source="cwru",
    ),
    "mfpt": DataSet(
        description="MFPT fault files (train_data/, test_data/) from MathWorks' "
        "redistribution mathworks/RollingElementBearingFaultDiagnosis-Data",
        notice=f"cite: {MFPT_CITATION}",
        base_url="https://github.com/mathworks/RollingElementBearingFaultDiagnosis-Data/raw/"
        "master/",
        registry=REGISTRY / "mfpt.txt",
        import_source="mfpt",
        licence=MFPT_LICENCE,
    ),
    "pu": DataSet(
        description="Paderborn (KAt) 6203 subset, data/KAT/KATData0-3.mat of "
        "ChaoyingYang/SuperGraph, commit 044518ff, re-joined into 12 recordings",
        notice="cite: Yang, Zhou & Liu, IEEE Trans. Ind. Electron. 2021, doi "
        "10.1109/TIE.2021.3075871, and Lessmeier et al., PHM Europe 2016 (the source "
        "repository has no licence file)",
        base_url="https://github.com/ChaoyingYang/SuperGraph/raw/044518ff/data/KAT/",
        registry=REGISTRY / "pu_6203.csv",
        import_source="manifest",
        import_file="manifest.csv",
        converted=True,
    ),
}


class FetchError(ValueError):
    """A download or a file that cannot be used; the message names the file."""


def _stderr(message: str) -> None:
    print(message, file=sys.stderr)


def read_registry(path: Traversable | Path) -> dict[str, str]:
    """File name -> sha256 of a registry: a pooch registry file (``name sha256`` per line,
    ``#`` comments), or a manifest CSV with a ``sha256`` column (`manifest_table`)."""
    if path.name.endswith(".csv"):
        with resources.as_file(path) as file:
            return {row["path"]: row["sha256"] for row in manifest_table(file)}
    registry = pooch.Pooch(path="", base_url="")
    with path.open("r", encoding="utf-8") as stream:
        registry.load_registry(stream)
    return registry.registry


def kat_recordings(path: str | Path) -> dict[int, np.ndarray]:
    """The windows of a SuperGraph ``KATData<k>.mat`` re-joined per class.

    Parameters
    ----------
    path
        A MATLAB file with ``data``, one window per row (300 windows of 2560 points at 64 kHz,
        100 consecutive windows per class), and ``label``, the class number of each window
        (1 healthy, 2 and 3 the faults), as its data/KAT/Description.txt describes them.

    Returns
    -------
    dict
        Class number -> the class's windows end to end in file order, 1-D float32.

    Raises
    ------
    ImportFileError
        The file, or either variable, is missing, unreadable or of another shape.
    """
    data, _ = read_mat_variable(Path(path), "data")
    labels, _ = read_mat_variable(Path(path), "label")
    labels = labels.reshape(-1)
    if data.ndim != 2 or labels.size != data.shape[0] or np.any(labels != np.round(labels)):
        raise ImportFileError(
            f"{path}: need 'data' [windows, points] and an integer 'label' per window; got "
            f"shapes {data.shape} and {labels.shape}"
        )
    return {
        int(number): data[labels == number].astype(np.float32).reshape(-1)
        for number in np.unique(labels)
    }


def _present(path: Path, expected: str) -> bool:
    """Whether `path` holds the registry's file (False: absent); FetchError if it holds
    another."""
    if not path.is_file():
        return False
    found = pooch.file_hash(str(path))
    if found != expected:
        raise FetchError(
            f"{path}: sha256 {found}, the registry says {expected}: not the published file, "
            "not used (delete it to fetch it again)"
        )
    return True


class _Downloader:
    """pooch's HTTP downloader, remembering the sha256 of what arrived (pooch deletes a
    download that fails its check, and the message names both hashes)."""

    def __init__(self) -> None:
        self.http = pooch.HTTPDownloader(progressbar=sys.stderr.isatty())
        self.received = ""

    def __call__(self, url: str, output_file: str, pup) -> None:
        self.received = ""
        self.http(url, output_file, pup)
        self.received = pooch.file_hash(output_file)


@contextmanager
def _quiet_pooch() -> Iterator[None]:
    """pooch's own log lines off (fetch says what it does); its level restored after."""
    logger = pooch.get_logger()
    level = logger.level
    logger.setLevel(logging.WARNING)
    try:
        yield
    finally:
        logger.setLevel(level)


def _download(pup: pooch.Pooch, name: str) -> Path:
    """Fetch registry file `name` of `pup` (known sha256, or None: any), with the errors
    as FetchErrors naming the file and its URL."""
    url = pup.get_url(name)
    downloader = _Downloader()
    try:
        return Path(pup.fetch(name, downloader=downloader))
    except requests.HTTPError as error:
        response = error.response
        raise FetchError(
            f"{name}: cannot download {url}: HTTP {response.status_code} {response.reason}"
        ) from None
    except requests.RequestException as error:
        reason = " ".join(str(error).split())
        raise FetchError(
            f"{name}: the download from {url} failed ({type(error).__name__}: {reason}); "
            "nothing was kept under its name: run fetch again to resume"
        ) from None
    except ValueError:  # pooch's sha256 check (it has deleted the download)
        if not downloader.received:
            raise
        raise FetchError(
            f"{name}: the download from {url} has sha256 {downloader.received}, the registry "
            f"says {pup.registry[name]}: the published file changed; not kept"
        ) from None


def _pooch(directory: Path, base_url: str, registry: dict, retries: int) -> pooch.Pooch:
    return pooch.Pooch(
        path=directory,
        base_url=base_url,
        registry=registry,
        urls={name: base_url + quote(name) for name in registry},
        retry_if_failed=retries,
        allow_updates=False,
    )


def _fetch_files(
    registry: dict[str, str], directory: Path, base_url: str, retries: int, log
) -> int:
    """Download the registry's files that are not present; the number downloaded."""
    missing = [name for name in sorted(registry) if not _present(directory / name, registry[name])]
    for name in sorted(set(registry) - set(missing)):
        log(f"  {name}: already present, sha256 verified")
    pup = _pooch(directory, base_url, registry, retries)
    for name in missing:
        size = _download(pup, name).stat().st_size
        log(f"  {name}: fetched {size / 1e6:.1f} MB, sha256 verified")
    return len(missing)


def _fetch_converted(
    registry: dict[str, str], directory: Path, base_url: str, retries: int, log
) -> int:
    """Make the registry's converted files (`KAT_FILE`) that are not present: each source
    downloaded into a temporary folder, converted there, every file it gives checked
    and only then moved into `directory`; the number of sources downloaded."""
    wanted: dict[str, dict[str, int]] = {}  # source .mat -> {converted file: class number}
    for name in sorted(registry):
        match = KAT_FILE.match(name)
        if match is None:
            raise FetchError(f"{name}: not a converted KATData<k>_label<n>.npy file name")
        if _present(directory / name, registry[name]):
            log(f"  {name}: already present, sha256 verified")
        else:
            wanted.setdefault(f"{match['source']}.mat", {})[name] = int(match["label"])
    directory.mkdir(parents=True, exist_ok=True)
    for source, files in wanted.items():
        # a hidden folder beside the results (one file system: the moves are renames)
        with tempfile.TemporaryDirectory(prefix=".fetch-", dir=directory) as work:
            pup = _pooch(Path(work), base_url, {source: None}, retries)
            try:
                recordings = kat_recordings(_download(pup, source))
            except ImportFileError as error:
                raise FetchError(f"{source} from {pup.get_url(source)}: {error}") from None
            wrong = []
            for name, number in files.items():
                if number not in recordings:
                    wrong.append(f"{name} (the file has no windows of class {number})")
                    continue
                converted = Path(work) / name
                np.save(converted, recordings[number])
                if (found := pooch.file_hash(str(converted))) != registry[name]:
                    wrong.append(f"{name} (sha256 {found}, the registry says {registry[name]})")
            if wrong:
                raise FetchError(
                    f"{source} from {pup.get_url(source)}: the converted {', '.join(wrong)} "
                    "do not match the registry: deleted (the source file changed or its "
                    "layout is not the one expected)"
                )
            for name in files:
                Path(work, name).replace(directory / name)
                log(f"  {name}: converted from {source}, sha256 verified")
    return len(wanted)


def _write_text(path: Path, text: str, log) -> None:
    """Write `text` to `path` atomically; FetchError if `path` holds another text."""
    if path.is_file():
        if path.read_text(encoding="utf-8") != text:
            raise FetchError(
                f"{path}: differs from the one fetch writes, not replaced (delete it to write "
                "it again)"
            )
        log(f"  {path.name}: already present")
        return
    with atomic_output(path) as temporary:
        temporary.write_text(text, encoding="utf-8")
    log(f"  {path.name}: written")


def fetch_dataset(
    name: str,
    directory: str | Path,
    *,
    base_url: str | None = None,
    registry: Traversable | Path | None = None,
    retries: int = RETRIES,
    log: Callable[[str], None] = _stderr,
) -> str:
    """Download data set `name` (`DATASETS`) into `directory`, every file checked.

    Parameters
    ----------
    name
        ``cwru``, ``mfpt`` or ``pu``.
    directory
        Where the files go (created), under their registry names.
    base_url
        Another folder holding the same files (a mirror; default: the data set's source).
    registry
        Another registry file, in the data set's format (`read_registry`).
    retries
        Further tries of a failed download.
    log
        Where the progress lines go (default: stderr).

    Returns
    -------
    str
        The ``diagnosis import`` command that reads the fetched directory.

    Raises
    ------
    FetchError
        An unknown name; a file present with another sha256; a download that fails, or
        whose sha256 (or that of a file converted from it) differs from the registry's.
    """
    if name not in DATASETS:
        raise FetchError(f"unknown data set {name!r}; known: {', '.join(DATASETS)}")
    dataset = DATASETS[name]
    directory = Path(directory)
    base_url = dataset.base_url if base_url is None else base_url.rstrip("/") + "/"
    if urlsplit(base_url).scheme not in ("http", "https"):
        raise FetchError(f"base URL {base_url!r}: need an http:// or https:// URL")
    registry = dataset.registry if registry is None else registry
    files = read_registry(registry)
    log(f"fetch {name}: {dataset.description}; files from {base_url}")
    log(dataset.notice)
    if dataset.licence:
        log("licence: " + "; ".join(dataset.licence.splitlines()))
    get_files = _fetch_converted if dataset.converted else _fetch_files
    with _quiet_pooch():
        downloads = get_files(files, directory, base_url, retries, log)
    if dataset.licence:
        _write_text(directory / "license.txt", dataset.licence, log)
    if dataset.import_file:  # the manifest: the registry itself
        _write_text(directory / dataset.import_file, registry.read_text(encoding="utf-8"), log)
    log(f"{directory}: {len(files)} files verified, {downloads} download(s)")
    target = directory / dataset.import_file
    return (
        f"diagnosis import {dataset.import_source} {shlex.quote(str(target))} --out data/{name}.h5"
    )
