#!/usr/bin/env python3
"""Prune stale build artefacts from a shared cargo target directory.

A target dir shared by many clean clones (CI, sessions) keeps every
superseded build of every crate in `<profile>/deps`: each dependency or
flag change adds a new hash and the old one stays. On a 2-core machine with
zenoh, webrtc and GStreamer that reached 70 GB and filled the disk. This
keeps the newest `--keep` builds per crate name and kind (by modification
time) and deletes the rest, plus `<profile>/incremental` when it grows past
`--max-incremental-gb`, and only once the whole directory is larger than
`--above-gb`: a crate has several live builds at once (the binaries, the
tests, clippy's metadata, other feature sets), and deleting a live one costs
a rebuild, so a warm directory of normal size is left alone. Cargo rebuilds
anything it still needs.

Usage: prune-target.py [TARGET_DIR] [--keep N] [--above-gb G] [--max-incremental-gb G]
"""
import argparse
import os
import re
import shutil
import sys
from collections import defaultdict

# name-<16 hex hash>[.ext]: rlib, rmeta, so, d, test binaries (no ext).
ARTEFACT = re.compile(r"^(?P<name>.+)-(?P<hash>[0-9a-f]{16})(?P<ext>\.[A-Za-z0-9.]+)?$")


def dir_size(path):
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_size
            except OSError:
                pass
    return total


def prune_deps(deps, keep):
    """Groups deps/ files by (name, ext), keeps the newest `keep` hashes."""
    by_name = defaultdict(lambda: defaultdict(list))
    for entry in os.scandir(deps):
        m = ARTEFACT.match(entry.name)
        if not m or not entry.is_file(follow_symlinks=False):
            continue
        by_name[m["name"]][m["hash"]].append(entry)
    freed = 0
    for name, hashes in by_name.items():
        # A hash's age is that of its newest file.
        ranked = sorted(hashes.items(), key=lambda kv: max(e.stat().st_mtime for e in kv[1]), reverse=True)
        for _, entries in ranked[keep:]:
            for e in entries:
                try:
                    freed += e.stat().st_size
                    os.remove(e.path)
                except OSError as err:
                    print(f"prune-target: {e.path}: {err}", file=sys.stderr)
    return freed


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target", nargs="?", default=os.environ.get("CARGO_TARGET_DIR", "target"))
    ap.add_argument("--keep", type=int, default=6, help="builds kept per crate (default 6)")
    ap.add_argument("--above-gb", type=float, default=45.0, help="prune only above this size (default 45)")
    ap.add_argument("--max-incremental-gb", type=float, default=4.0)
    args = ap.parse_args()
    if not os.path.isdir(args.target):
        print(f"prune-target: {args.target} does not exist, nothing to prune")
        return
    size = dir_size(args.target)
    if size < args.above_gb * 1e9:
        print(f"prune-target: {args.target} holds {size / 1e9:.1f} GB (< {args.above_gb:g}), left alone")
        return
    freed = 0
    for profile in ("debug", "release"):
        base = os.path.join(args.target, profile)
        deps = os.path.join(base, "deps")
        if os.path.isdir(deps):
            freed += prune_deps(deps, args.keep)
        inc = os.path.join(base, "incremental")
        if os.path.isdir(inc):
            size = dir_size(inc)
            if size > args.max_incremental_gb * 1e9:
                shutil.rmtree(inc, ignore_errors=True)
                freed += size
    print(f"prune-target: freed {freed / 1e9:.1f} GB in {args.target}")


if __name__ == "__main__":
    main()
