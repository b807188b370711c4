#!/usr/bin/env python3
"""Check that `pip install ./python` reuses the test build.

maturin builds crates/py alone, without the dev-dependencies that
`cargo test --workspace` builds, and cargo resolves the features of shared
crates for each build on its own. If they differ, the Python build compiles
the workspace's crates and everything under them a second time (about 4
minutes of a clean CI run). This script, run by scripts/test.sh after the
test build, compares the artifacts of the two builds: every workspace crate
the Python module uses must be the test build's; if not, it prints the
shared crates whose features differ, to add to crates/py/Cargo.toml.

Usage: scripts/check_shared_build.py   (from the repository root)
"""

import json
import subprocess
import sys


def artifacts(args):
    """package id -> (set of rlib file names, set of feature lists)."""
    out = subprocess.run(
        ["cargo", *args, "--release", "--message-format=json"],
        check=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    ).stdout
    found = {}
    for line in out.splitlines():
        try:
            m = json.loads(line)
        except json.JSONDecodeError:
            continue
        if m.get("reason") != "compiler-artifact" or "lib" not in m["target"]["kind"]:
            continue
        files, features = found.setdefault(m["package_id"], (set(), set()))
        files.update(f.rsplit("/", 1)[-1] for f in m["filenames"] if f.endswith(".rlib"))
        features.add(",".join(sorted(m["features"])))
    return found


def name(package_id):
    return package_id.rsplit("/", 1)[-1]


def main():
    tests = artifacts(["test", "--workspace", "--no-run"])
    python = artifacts(["build", "-p", "tclrl-py"])
    rebuilt = sorted(
        name(p) for p, (files, _) in python.items()
        if p.startswith("path+file:") and p in tests and not files <= tests[p][0]
    )
    if not rebuilt:
        print("the Python module's build reuses the test build's workspace crates")
        return 0
    print("pip install ./python would compile these workspace crates again:", ", ".join(rebuilt))
    print("shared crates whose features differ (test build | Python build):")
    for p, (_, features) in sorted(python.items()):
        if p in tests and features != tests[p][1]:
            print(f"  {name(p)}: {sorted(tests[p][1])} | {sorted(features)}")
    print("enable the test build's features in crates/py/Cargo.toml (see the comment there)")
    return 1


if __name__ == "__main__":
    sys.exit(main())
