"""Signal chunks filtered by datagen.chunks are what HDF5's own filters make: HDF5 reads them
back (decompressing and checking their fletcher32), and with zlib they are HDF5's to the byte."""

import zlib

import h5py
import numpy as np
import pytest

from datagen import chunks
from datagen.io import GZIP_LEVEL, signal_filters


def _dataset(file: h5py.File, shape, compression: str = "gzip") -> h5py.Dataset:
    return file.create_dataset(
        "signals", shape=shape, dtype=np.float32, chunks=(1, *shape[1:]),
        **signal_filters(compression),
    )  # fmt: skip


@pytest.mark.parametrize("length", [1, 7, 360, 1001, 25600])
def test_hdf5_reads_the_chunks_back_and_their_checksums_match(tmp_path, length):
    # Random signals of several lengths: compressed chunks of odd and even byte counts.
    rows = np.random.default_rng(length).standard_normal((4, 2, length)).astype(np.float32)
    rows[1] = 0.0  # a chunk that compresses to almost nothing
    path = tmp_path / "direct.h5"
    with h5py.File(path, "w") as file:
        node = _dataset(file, rows.shape)
        assert chunks.is_gzip_layout(node, GZIP_LEVEL)
        chunks.write_rows(node, 0, rows, GZIP_LEVEL)
    with h5py.File(path, "r") as file:
        assert np.array_equal(file["signals"][:], rows)  # OSError on a checksum mismatch


def test_with_zlib_a_chunk_is_hdf5s_own_to_the_byte(tmp_path, monkeypatch):
    monkeypatch.setattr(chunks, "_deflate_library", zlib)
    rows = np.random.default_rng(3).standard_normal((3, 2, 5000)).astype(np.float32)
    with h5py.File(tmp_path / "h5py.h5", "w") as file:
        node = _dataset(file, rows.shape)
        node[:] = rows  # HDF5's filters
        for index, row in enumerate(rows):
            _, stored = node.id.read_direct_chunk((index, 0, 0))
            assert chunks.gzip_chunk(row, GZIP_LEVEL) == stored


def test_fletcher32_known_values():
    # Hand-computed from the definition (H5checksum.c): words 0x0102, 0x0304; odd tail 0x05.
    assert chunks.fletcher32(b"") == 0
    assert chunks.fletcher32(b"\x01\x02\x03\x04") == ((0x0102 * 2 + 0x0304) << 16) | 0x0406
    assert chunks.fletcher32(b"\x01\x02\x03\x04\x05") == (0x0E0E << 16) | 0x0906


def test_other_layouts_go_through_h5py(tmp_path):
    rows = np.random.default_rng(4).standard_normal((2, 1, 300)).astype(np.float32)
    with h5py.File(tmp_path / "other.h5", "w") as file:
        lzf = _dataset(file, rows.shape, "lzf")
        level_4 = file.create_dataset(
            "level_4", shape=rows.shape, dtype=np.float32, chunks=(1, 1, 300),
            compression="gzip", compression_opts=4, shuffle=True, fletcher32=True,
        )  # fmt: skip
        whole = file.create_dataset("whole", shape=rows.shape, dtype=np.float32, chunks=rows.shape)
        for node in (lzf, level_4, whole):
            assert not chunks.is_gzip_layout(node, GZIP_LEVEL)
            chunks.write_rows(node, 0, rows, GZIP_LEVEL)
            assert np.array_equal(node[:], rows)
