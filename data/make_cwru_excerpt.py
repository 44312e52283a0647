"""Build data/cwru_excerpt.h5: the first seconds of seven CWRU 12 kHz drive-end recordings
(4 s healthy at 0 hp; 2 s of each of two inner, outer and ball faults at 0 and 2 hp), as 1 s
samples at 12 kHz in m/s^2: 4 samples per class.

Usage: python data/make_cwru_excerpt.py CWRU_DIR (the CWRU 12 kHz drive-end .mat files).
The source files' names and sha256 go into the root attribute ``source_files``.
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import replace
from pathlib import Path

from datagen.geometry import bearing
from diagnosis.importers import (
    CWRU_CITATION,
    CWRU_FS,
    CWRU_SOURCE,
    read_cwru_file,
    summary_line,
    write_recordings,
)

SECONDS = {
    "normal_0_97.mat": 4,
    "12k_Drive_End_IR007_0_105.mat": 2,
    "12k_Drive_End_IR021_2_211.mat": 2,
    "12k_Drive_End_OR007@6_0_130.mat": 2,
    "12k_Drive_End_OR021@6_2_236.mat": 2,
    "12k_Drive_End_B007_0_118.mat": 2,
    "12k_Drive_End_B021_2_224.mat": 2,
}
"""Source file -> seconds taken from its start."""
REPOSITORY = Path(__file__).resolve().parent.parent
OUT = REPOSITORY / "data" / "cwru_excerpt.h5"


def main(directory: Path) -> None:
    recordings, provenance = [], []
    for name, seconds in SECONDS.items():
        path = directory / name
        recording = read_cwru_file(path)
        recordings.append(replace(recording, signal=recording.signal[: int(seconds * CWRU_FS)]))
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        provenance.append({"file": name, "sha256": digest, "seconds": seconds})
    write_recordings(
        OUT,
        recordings,
        bearing=bearing("6205"),
        source=CWRU_SOURCE,
        length=int(CWRU_FS),
        extra_attrs={
            "citation": CWRU_CITATION,
            "excerpt": "the first seconds of each file (source_files), cut into 1 s samples; "
            "the 48 kHz normal baseline resampled to 12 kHz; drive-end accelerometer, "
            "g -> m/s^2",
            "source_files": json.dumps(provenance),
            "source_copy": "github.com/yyxyz/CaseWesternReserveUniversityData (b19e5a7e)",
            "made_by": "data/make_cwru_excerpt.py",
        },
    )
    print(summary_line(OUT))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python data/make_cwru_excerpt.py CWRU_DIR")
    main(Path(sys.argv[1]))
