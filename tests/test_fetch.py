"""``diagnosis fetch`` (diagnosis.fetch) against a local HTTP server on 127.0.0.1: downloads
verified against the registry, nothing downloaded twice, a changed, missing or interrupted
download an error naming the file (exit status 2, one line) with nothing under its name, a
rerun completing it; the Paderborn conversion; the fetched directories import as they are."""

import hashlib
import http.server
import io
import re
import threading
from dataclasses import replace
from pathlib import Path
from urllib.parse import quote, unquote, urlsplit

import numpy as np
import pytest
import scipy.io

from diagnosis import fetch
from diagnosis.fetch import DATASETS, KAT_FILE, FetchError, fetch_dataset, read_registry
from diagnosis.importers import CWRU_NAME, MFPT_NAME, ImportFileError

from .test_importers import cwru_file, mfpt_file, run

SOURCE = "/source/"
"""The folder of the served files in the server's URLs."""
CWRU_FILES = ("12k_Drive_End_B007_0_118.mat", "12k_Drive_End_OR007@6_0_130.mat")
PU_HEADER = "path,label,fs,rpm,recording,bearing,file_label,condition,sha256\n"


class _Handler(http.server.BaseHTTPRequestHandler):
    """Serves `server.files` (URL path -> bytes), 404 for others; a path in
    `server.truncated` gets its full Content-Length but half its body, then the connection
    closes. Every requested path goes to `server.requested` as sent (URL-encoded)."""

    def do_GET(self):
        self.server.requested.append(self.path)
        path = unquote(urlsplit(self.path).path)
        body = self.server.files.get(path)
        if body is None:
            self.send_error(404, "File not found")
            return
        self.send_response(200)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body[: len(body) // 2] if path in self.server.truncated else body)

    def log_message(self, *args):
        pass


@pytest.fixture
def server(monkeypatch):
    monkeypatch.setenv("NO_PROXY", "127.0.0.1")
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
    httpd.files, httpd.truncated, httpd.requested = {}, set(), []
    httpd.url = f"http://127.0.0.1:{httpd.server_port}{SOURCE}"
    thread = threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True)
    thread.start()
    yield httpd
    httpd.shutdown()
    httpd.server_close()


def publish(server, files: dict[str, bytes], directory: Path) -> Path:
    """Serve `files` (registry name -> content) and write their registry into `directory`."""
    lines = []
    for name, content in files.items():
        server.files[SOURCE + name] = content
        lines.append(f"{name} {hashlib.sha256(content).hexdigest()}\n")
    registry = directory / "registry.txt"
    registry.write_text("# a test registry\n" + "".join(lines))
    return registry


def cwru_sources(directory: Path) -> dict[str, bytes]:
    rng = np.random.default_rng(0)
    return {
        name: cwru_file(directory, name, rng.normal(size=12000)).read_bytes() for name in CWRU_FILES
    }


def quiet(lines: list[str]):
    return lines.append


def finals(directory: Path) -> list[str]:
    """The visible files under `directory` (the temporary ones are hidden or 'tmp...')."""
    return sorted(
        str(path.relative_to(directory))
        for path in directory.rglob("*")
        if path.is_file() and not path.name.startswith((".", "tmp"))
    )


def test_registries_name_every_file_the_importers_read():
    cwru = read_registry(DATASETS["cwru"].registry)
    assert len(cwru) == 41 and all(CWRU_NAME.match(name) for name in cwru)
    assert [name for name in cwru if name.startswith("normal")] == ["normal_0_97.mat"]
    mfpt = read_registry(DATASETS["mfpt"].registry)
    assert len(mfpt) == 14
    for name in mfpt:
        folder, file = name.split("/")
        assert folder in ("train_data", "test_data") and MFPT_NAME.match(file)
    pu = read_registry(DATASETS["pu"].registry)
    assert sorted(pu) == [f"KATData{k}_label{n}.npy" for k in range(4) for n in (1, 2, 3)]
    hashes = [*cwru.values(), *mfpt.values(), *pu.values()]
    assert len(set(hashes)) == 67 and all(re.fullmatch("[0-9a-f]{64}", h) for h in hashes)


def test_fetch_verifies_and_a_second_fetch_downloads_nothing(tmp_path, server):
    (tmp_path / "src").mkdir()
    registry = publish(server, cwru_sources(tmp_path / "src"), tmp_path)
    out, lines = tmp_path / "cwru", []
    command = fetch_dataset(
        "cwru", out, base_url=server.url, registry=registry, retries=0, log=quiet(lines)
    )
    assert command == f"diagnosis import cwru {out} --out data/cwru.h5"
    assert finals(out) == sorted(CWRU_FILES)
    assert sorted(server.requested) == sorted(SOURCE + quote(name) for name in CWRU_FILES)
    assert SOURCE + "12k_Drive_End_OR007%406_0_130.mat" in server.requested
    assert sum("fetched" in line and "sha256 verified" in line for line in lines) == 2
    for name in CWRU_FILES:
        assert (out / name).read_bytes() == server.files[SOURCE + name]

    server.requested.clear()
    lines.clear()
    fetch_dataset("cwru", out, base_url=server.url, registry=registry, log=quiet(lines))
    assert server.requested == []
    assert sum("already present, sha256 verified" in line for line in lines) == 2
    status, _, stderr = run(["import", "cwru", out, "--out", tmp_path / "cwru.h5"])
    assert status == 0, stderr


def test_cli_prints_the_import_command_last(tmp_path, server, monkeypatch):
    (tmp_path / "src").mkdir()
    registry = publish(server, cwru_sources(tmp_path / "src"), tmp_path)
    monkeypatch.setitem(DATASETS, "cwru", replace(DATASETS["cwru"], registry=registry))
    out = tmp_path / "my data"
    status, stdout, stderr = run(["fetch", "cwru", "--dir", out, "--base-url", server.url])
    assert status == 0, stderr
    assert stdout == f"diagnosis import cwru '{out}' --out data/cwru.h5\n"
    assert "cite: Case Western Reserve University Bearing Data Center" in stderr
    assert f"{out}: 2 files verified, 2 download(s)" in stderr


def test_changed_file_is_an_error_naming_it_and_both_hashes(tmp_path, server):
    (tmp_path / "src").mkdir()
    registry = publish(server, cwru_sources(tmp_path / "src"), tmp_path)
    name = CWRU_FILES[1]
    expected = hashlib.sha256(server.files[SOURCE + name]).hexdigest()
    server.files[SOURCE + name] = b"another file"
    out = tmp_path / "cwru"
    with pytest.raises(FetchError) as error:
        fetch_dataset("cwru", out, base_url=server.url, registry=registry, retries=1, log=quiet([]))
    message = str(error.value)
    assert name in message and expected in message
    assert hashlib.sha256(b"another file").hexdigest() in message
    assert server.requested.count(SOURCE + quote(name)) == 2  # pooch's retry
    assert finals(out) == [CWRU_FILES[0]]
    assert list(out.iterdir()) == [out / CWRU_FILES[0]]  # no temporary file left either


def error_line(stderr: str) -> str:
    """The error of a command's stderr: its last line, the only one that is an error."""
    errors = [line for line in stderr.splitlines() if line.startswith("diagnosis: error: ")]
    assert errors == stderr.splitlines()[-1:], stderr
    return errors[0]


def test_cli_errors_are_one_line_exit_2(tmp_path, server):
    """Against the bundled registry: a 404, a changed file, an interrupted download."""
    first = sorted(read_registry(DATASETS["cwru"].registry))[0]
    url = server.url + first
    out = tmp_path / "cwru"
    argv = ["fetch", "cwru", "--dir", out, "--base-url", server.url, "--retries", "0"]

    status, stdout, stderr = run(argv)
    assert (status, stdout) == (2, "")
    assert f"cannot download {url}: HTTP 404" in error_line(stderr)

    server.files[SOURCE + first] = b"not the CWRU file"
    status, _, stderr = run(argv)
    assert status == 2
    assert re.search(
        f"{first}: the download from {url} has sha256 [0-9a-f]{{64}}, the registry "
        "says [0-9a-f]{64}: the published file changed",
        error_line(stderr),
    )

    server.truncated.add(SOURCE + first)
    status, _, stderr = run(argv)
    assert status == 2
    assert f"{first}: the download from {url} failed" in error_line(stderr)
    assert error_line(stderr).endswith("run fetch again to resume")
    assert finals(out) == []

    status, _, stderr = run([*argv[:-1], "-1"])
    assert status == 2 and "--retries must be >= 0" in error_line(stderr)
    status, _, stderr = run(["fetch", "mfpt", "--dir", out, "--base-url", "mirror/files"])
    assert status == 2 and "need an http:// or https:// URL" in error_line(stderr)


def test_interrupted_download_leaves_nothing_and_a_rerun_completes(tmp_path, server):
    (tmp_path / "src").mkdir()
    registry = publish(server, cwru_sources(tmp_path / "src"), tmp_path)
    broken = SOURCE + CWRU_FILES[1]
    server.truncated.add(broken)
    out = tmp_path / "cwru"
    with pytest.raises(FetchError, match="failed .*nothing was kept under its name"):
        fetch_dataset("cwru", out, base_url=server.url, registry=registry, retries=0, log=quiet([]))
    assert list(out.iterdir()) == [out / CWRU_FILES[0]]

    server.truncated.clear()
    server.requested.clear()
    fetch_dataset("cwru", out, base_url=server.url, registry=registry, log=quiet([]))
    assert server.requested == [quote(broken)]
    assert (out / CWRU_FILES[1]).read_bytes() == server.files[broken]


def test_a_present_file_with_other_content_is_an_error_and_kept(tmp_path, server):
    (tmp_path / "src").mkdir()
    registry = publish(server, cwru_sources(tmp_path / "src"), tmp_path)
    out = tmp_path / "cwru"
    out.mkdir()
    (out / CWRU_FILES[0]).write_bytes(b"edited")
    with pytest.raises(FetchError, match=f"{CWRU_FILES[0]}: sha256 .* not the published file"):
        fetch_dataset("cwru", out, base_url=server.url, registry=registry, log=quiet([]))
    assert (out / CWRU_FILES[0]).read_bytes() == b"edited"
    assert server.requested == []


def test_unknown_data_set_exits_2_listing_the_three(tmp_path):
    status, _, stderr = run(["fetch", "xjtu", "--dir", tmp_path])
    assert status == 2 and stderr.count("\n") == 1
    assert all(name in error_line(stderr) for name in ("cwru", "mfpt", "pu"))
    with pytest.raises(FetchError, match="unknown data set 'xjtu'; known: cwru, mfpt, pu"):
        fetch_dataset("xjtu", tmp_path)


def test_mfpt_prints_and_writes_the_licence_and_imports(tmp_path, server):
    rng = np.random.default_rng(1)
    names = ("train_data/InnerRaceFault_vload_1.mat", "test_data/OuterRaceFault_vload_6.mat")
    files = {
        name: mfpt_file(tmp_path / "src", name, rng.normal(size=48828)).read_bytes()
        for name in names
    }
    registry = publish(server, files, tmp_path)
    out, lines = tmp_path / "mfpt", []
    command = fetch_dataset("mfpt", out, base_url=server.url, registry=registry, log=quiet(lines))
    assert any(line.startswith("licence: ") and "CC BY-NC-SA 4.0" in line for line in lines)
    assert "CC BY-NC-SA 4.0" in (out / "license.txt").read_text()
    assert finals(out) == sorted([*names, "license.txt"])
    assert command == f"diagnosis import mfpt {out} --out data/mfpt.h5"
    status, _, stderr = run(["import", "mfpt", out, "--out", tmp_path / "mfpt.h5"])
    assert status == 0, stderr


def kat_source(rng, points: int = 64) -> tuple[bytes, np.ndarray, np.ndarray]:
    """A KATData<k>.mat in the source's layout: 'data' [300, points] float64, 'label' [300, 1]
    (100 consecutive windows of each class 1, 2, 3)."""
    data = rng.normal(size=(300, points))
    labels = np.repeat([1.0, 2.0, 3.0], 100)[:, None]
    stream = io.BytesIO()
    scipy.io.savemat(stream, {"data": data, "label": labels})
    return stream.getvalue(), data, labels


def npy_sha256(array: np.ndarray) -> str:
    stream = io.BytesIO()
    np.save(stream, array)
    return hashlib.sha256(stream.getvalue()).hexdigest()


def pu_registry(directory: Path, hashes: dict[str, str]) -> Path:
    rows = [
        f"{name},{['healthy', 'outer', 'inner'][int(KAT_FILE.match(name)['label']) - 1]},"
        f"64000,1500,{number},6203,{KAT_FILE.match(name)['label']},test,{sha256}\n"
        for number, (name, sha256) in enumerate(sorted(hashes.items()), start=1)
    ]
    path = directory / "pu_registry.csv"
    path.write_text(PU_HEADER + "".join(rows))
    return path


def test_pu_is_converted_verified_and_imports_by_its_manifest(tmp_path, server):
    content, data, labels = kat_source(np.random.default_rng(2))
    server.files[SOURCE + "KATData0.mat"] = content
    windows = {n: data[labels[:, 0] == n] for n in (1, 2, 3)}
    registry = pu_registry(
        tmp_path,
        {
            f"KATData0_label{n}.npy": npy_sha256(w.astype(np.float32).ravel())
            for n, w in windows.items()
        },
    )
    out, lines = tmp_path / "pu", []
    command = fetch_dataset("pu", out, base_url=server.url, registry=registry, log=quiet(lines))
    assert command == f"diagnosis import manifest {out / 'manifest.csv'} --out data/pu.h5"
    assert finals(out) == [
        "KATData0_label1.npy",
        "KATData0_label2.npy",
        "KATData0_label3.npy",
        "manifest.csv",
    ]
    assert list(out.glob(".*")) == []  # the downloaded .mat went with its temporary folder
    np.testing.assert_array_equal(
        np.load(out / "KATData0_label2.npy"), data[100:200].ravel().astype(np.float32)
    )
    assert (out / "manifest.csv").read_text() == registry.read_text()
    status, _, stderr = run(
        ["import", "manifest", out / "manifest.csv", "--out", tmp_path / "pu.h5", "--length", "640"]
    )
    assert status == 0, stderr
    assert "30 samples of 640 points at 64000 Hz from 3 recordings" in stderr

    server.requested.clear()
    fetch_dataset("pu", out, base_url=server.url, registry=registry, log=quiet([]))
    assert server.requested == []


def test_pu_conversion_that_differs_deletes_and_names_the_files(tmp_path, server):
    content, data, _ = kat_source(np.random.default_rng(3))
    server.files[SOURCE + "KATData1.mat"] = content
    good = npy_sha256(data[:100].astype(np.float32).ravel())
    registry = pu_registry(tmp_path, {"KATData1_label1.npy": good, "KATData1_label2.npy": "0" * 64})
    out = tmp_path / "pu"
    with pytest.raises(FetchError) as error:
        fetch_dataset("pu", out, base_url=server.url, registry=registry, log=quiet([]))
    message = str(error.value)
    assert f"KATData1.mat from {server.url}KATData1.mat" in message
    assert "KATData1_label2.npy (sha256 " in message and "0" * 64 in message
    assert "KATData1_label1.npy" not in message and "deleted" in message
    assert list(out.iterdir()) == []  # the good one is not kept either: one source, one check


@pytest.mark.parametrize(
    ("variables", "message"),
    [
        ({"data": np.ones((3, 4))}, "no variable 'label'"),
        ({"data": np.ones((3, 4)), "label": np.ones(2)}, "shapes (3, 4) and (2,)"),
        ({"data": np.ones((3, 4)), "label": np.array([1.0, 1.5, 2.0])}, "an integer 'label'"),
    ],
)
def test_kat_recordings_needs_the_source_layout(tmp_path, variables, message):
    path = tmp_path / "KATData0.mat"
    scipy.io.savemat(path, variables)
    with pytest.raises(ImportFileError, match=re.escape(message)):
        fetch.kat_recordings(path)
