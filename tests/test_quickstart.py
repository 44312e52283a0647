"""docs/quickstart.md runs as written: every ```python block, in order, in one namespace, from
the repository root; then what its prose claims is checked in that namespace. And the public
API it introduces: every name of `datagen.__all__` and `diagnosis.__all__` documented, imported
lazily (datagen's without the diagnosis extra and matplotlib, diagnosis without torch until a
name needs it)."""

import inspect
import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import datagen
import diagnosis
from diagnosis.__main__ import EXTRA_MODULES

from .test_packaging import run_without

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / "docs" / "quickstart.md"
BLOCK = re.compile(r"^```python\n(.*?)^```$", re.MULTILINE | re.DOTALL)


@pytest.fixture(scope="module")
def page():
    """The namespace after the page's blocks ran; their temporary directory is removed after."""
    blocks = BLOCK.findall(PAGE.read_text())
    assert len(blocks) >= 8, "the page lost its python blocks"
    namespace = {"__name__": "quickstart"}
    try:
        with pytest.MonkeyPatch.context() as patch:
            patch.chdir(ROOT)  # the page reads data/cwru_excerpt.h5 relative to the root
            patch.setenv("MPLBACKEND", "Agg")
            for number, block in enumerate(blocks, 1):
                exec(compile(block, f"{PAGE.name}, python block {number}", "exec"), namespace)
        yield namespace
    finally:
        if "plt" in namespace:
            namespace["plt"].close("all")
        if "work" in namespace:
            shutil.rmtree(namespace["work"])


@pytest.mark.slow
def test_the_generated_files_have_the_stated_samples(page):
    data = page["data"]
    assert data.shape == (60, 1, 12000) and data.fs == 12000.0 and data.channels == ["y"]
    assert data.label_names == ["healthy", "inner", "outer", "ball"]
    assert page["generator"].classes == tuple(data.label_names) and page["generator"].fs == data.fs
    assert datagen.read_dataset(page["test_file"], load_signals=False).shape[0] == 30


@pytest.mark.slow
def test_the_sample_shown_is_an_outer_race_fault_with_its_line_at_bpfo(page):
    data, i = page["data"], page["i"]
    assert data.label_names[data.labels[i]] == "outer"
    assert page["fault_line"] == pytest.approx(page["rates"]["bpfo"], rel=0.03)
    assert (page["work"] / "sample.png").stat().st_size > 0


@pytest.mark.slow
def test_the_spec_run_shows_both_lines_of_the_compound_fault(page):
    run = page["run"]
    assert run.acceleration.shape == (2, 12000)
    freqs, amplitudes = page["freqs"], page["amplitudes"]
    for name in ("bpfo", "ball"):
        expected = run.frequencies[name]
        near = (freqs > 0.8 * expected) & (freqs < 1.2 * expected)
        assert freqs[near][np.argmax(amplitudes[near])] == pytest.approx(expected, abs=1.0)
    assert np.all(np.abs(page["rms_gap"]) < 0.01)


@pytest.mark.slow
def test_the_reports_have_the_stated_keys_and_figures(page):
    report, real, adapted = page["report"], page["real"], page["adapted"]
    for each in (page["metrics"]["validation"], report, real, adapted["report"]):
        assert 0 <= each["balanced_accuracy"] <= 1
    assert report["balanced_accuracy"] > 0.35  # 0.444 on the simulated test file (chance 0.25)
    assert real["balanced_accuracy"] > 0.25  # above chance on the real excerpt
    assert page["proba"].shape == (60, 4)
    assert sum(row["support"] for row in real["per_class"].values()) == 32
    assert sorted(path.name for path in (page["work"] / "adabn").iterdir()) == [
        "confusion.png",
        "embedding.png",
        "metrics.json",
        "model.pt",
    ]


@pytest.mark.parametrize("package", [datagen, diagnosis], ids=lambda package: package.__name__)
def test_every_public_name_has_a_numpydoc_docstring(package):
    assert sorted(package.__all__) == sorted(set(package.__all__))
    for name in package.__all__:
        value = getattr(package, name)
        doc = inspect.getdoc(value) or ""
        assert doc and not doc.startswith(" "), name
        if issubclass(type(value), type) and issubclass(value, Exception):
            continue  # a summary line
        if inspect.signature(value).parameters:
            assert re.search(r"^(Parameters|Attributes)\n-+$", doc, re.MULTILINE), name
        if inspect.isfunction(value):
            assert re.search(r"^Returns\n-+$", doc, re.MULTILINE), name
        assert name in dir(package)


@pytest.mark.slow
def test_the_datagen_api_needs_neither_the_diagnosis_extra_nor_matplotlib(tmp_path):
    code = """
    import sys
    import datagen

    for name in datagen.__all__:
        getattr(datagen, name)
    assert not {"torch", "sklearn", "matplotlib"} & set(sys.modules)
    """
    result = run_without(EXTRA_MODULES | {"matplotlib"}, code, tmp_path)
    assert result.returncode == 0, result.stderr


@pytest.mark.slow
def test_diagnosis_imports_torch_only_for_a_name_that_needs_it(tmp_path):
    code = """
    import diagnosis

    assert diagnosis.read_groups.__module__ == "diagnosis.groups"
    try:
        diagnosis.train
    except ModuleNotFoundError as error:
        assert error.name == "torch", error
    else:
        raise AssertionError("diagnosis.train imported without torch")
    """
    result = run_without({"torch", "sklearn"}, code, tmp_path)
    assert result.returncode == 0, result.stderr
