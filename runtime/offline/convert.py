"""`pantomap convert IN.amc --asf SKEL.asf --out OUT.bvh`."""

from __future__ import annotations

from pathlib import Path

from runtime.formats.asf_amc import bvh_from_asf_amc, find_asf_for_amc, read_amc, read_asf
from runtime.formats.bvh import write_bvh
from solver.errors import InputError


def convert_to_bvh(amc_path: Path, out: Path, asf_path: Path | None = None) -> None:
    """Write the AMC motion as BVH with the ASF's true bone geometry (ASF units, degrees)."""
    if amc_path.suffix.lower() != ".amc":
        raise InputError(amc_path, "convert reads ASF/AMC motion: expected an .amc file")
    asf = read_asf(asf_path if asf_path is not None else find_asf_for_amc(amc_path))
    bvh = bvh_from_asf_amc(asf, read_amc(amc_path, asf))
    write_bvh(out, bvh)
    print(f"wrote {out}: {bvh.num_frames} frames, {len(bvh.joints)} joints, "
          f"{1.0 / bvh.frame_time_s:g} fps")
