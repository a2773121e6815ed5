"""Cross-check of our Lanelet2 loader against the official `lanelet2` Python
package (FZI's C++ library with Python bindings): the same real map loaded by
both must give the same lanelets and each lanelet's centreline the same 2D
length within 1 cm.

Our side is `vehicle check-map --json MAP`. The Python side projects with
`LocalCartesianProjector` (GeographicLib's LocalCartesian, like ours) about the
origin our loader reports, the first node of the file.
"""
import importlib.metadata
import json
import os
import pathlib
import subprocess

import pytest

try:
    import lanelet2
    from lanelet2.io import Origin
    from lanelet2.projection import LocalCartesianProjector
except ImportError as e:  # the package is optional: tests/python/run.sh notes a failed install
    pytest.skip(f"python package lanelet2 not importable ({e}); pip install lanelet2==1.2.3",
                allow_module_level=True)

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN_DIR = pathlib.Path(os.environ.get("TANDEM_BIN_DIR")
                       or pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target")) / "debug")
TOLERANCE_M = 0.01


def shared_map():
    """The reference map, found like .ci/run and common/build.rs find shared data."""
    if os.environ.get("TANDEM_SHARED_DATA"):
        dirs = [pathlib.Path(os.environ["TANDEM_SHARED_DATA"])]
    else:
        dirs = [ROOT.parent / "shared" / "data", pathlib.Path("/work/shared/data")]
    for d in dirs:
        p = d / "maps" / "lanelet2_mapping_example.osm"
        if p.is_file():
            return p
    pytest.skip("shared map maps/lanelet2_mapping_example.osm absent from "
                + ", ".join(str(d) for d in dirs) + " (set TANDEM_SHARED_DATA)")


@pytest.fixture(scope="module")
def maps():
    path = shared_map()
    exe = BIN_DIR / "vehicle"
    if not exe.exists():
        pytest.fail(f"{exe} missing: run cargo build --bins first")
    out = subprocess.run([str(exe), "check-map", "--json", str(path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, f"vehicle check-map --json failed: {out.stderr}"
    ours = json.loads(out.stdout)
    assert ours["origin"] is not None, "the map is lat/lon: our loader must report its projection origin"
    origin = Origin(ours["origin"]["lat_deg"], ours["origin"]["lon_deg"])
    theirs, errors = lanelet2.io.loadRobust(str(path), LocalCartesianProjector(origin))
    for e in errors:
        print("lanelet2:", e)
    return ours, theirs


def test_same_lanelets_areas_and_regulatory_elements(maps):
    ours, theirs = maps
    their_ids = {ll.id for ll in theirs.laneletLayer}
    our_ids = {int(k) for k in ours["centerline_lengths_m"]}
    assert ours["lanelets"] == len(theirs.laneletLayer), (ours["lanelets"], len(theirs.laneletLayer))
    assert our_ids == their_ids, f"only ours: {sorted(our_ids - their_ids)}, only lanelet2: {sorted(their_ids - our_ids)}"
    assert ours["areas"] == len(theirs.areaLayer)
    assert ours["regulatory_elements"] == len(theirs.regulatoryElementLayer)


def test_centerline_lengths_match_within_1_cm(maps):
    ours, theirs = maps
    diffs = []
    for ll in theirs.laneletLayer:
        theirs_m = lanelet2.geometry.length2d(ll)
        ours_m = ours["centerline_lengths_m"][str(ll.id)]
        diffs.append((abs(ours_m - theirs_m), ll.id, ours_m, theirs_m))
    diffs.sort(reverse=True)
    worst = diffs[0]
    print(f"lanelet2 {importlib.metadata.version('lanelet2')} cross-check: {len(diffs)} centrelines, worst length difference "
          f"{worst[0]:.2g} m (lanelet {worst[1]}: ours {worst[2]:.4f} m, lanelet2 {worst[3]:.4f} m)")
    bad = [d for d in diffs if d[0] > TOLERANCE_M]
    assert not bad, (
        f"{len(bad)} of {len(diffs)} centreline lengths differ by more than {TOLERANCE_M} m; worst "
        + "; ".join(f"lanelet {i}: ours {o:.3f} m, lanelet2 {t:.3f} m (diff {d:.3f})" for d, i, o, t in bad[:5])
    )
