"""`runtime.live.heap.keep_freed_memory`: a frame's freed arrays are reused, not faulted in again.

Each case runs in its own interpreter, as the setting is process-wide."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

FRAMES = """
import resource, sys
import numpy as np
from runtime.live.heap import keep_freed_memory
if sys.argv[1] == "keep":
    assert keep_freed_memory()
def frame():          # what a live frame does: a few arrays of ~300 KB, written, freed
    arrays = [np.ones(40_000) for _ in range(4)]
    return sum(float(a[::512].sum()) for a in arrays)
for _ in range(20):
    frame()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):
    frame()
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 200)
"""


def faults_per_frame(mode: str) -> float:
    out = subprocess.run([sys.executable, "-c", FRAMES, mode], cwd=REPO, check=True,
                         capture_output=True, text=True, timeout=120)
    return float(out.stdout)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc only")
def test_freed_arrays_are_reused_instead_of_faulted_in_again():
    default = faults_per_frame("default")
    kept = faults_per_frame("keep")
    assert default > 50          # the default: each frame maps its arrays' pages afresh
    assert kept < 1
