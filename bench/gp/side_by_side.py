#!/usr/bin/env python3
"""The criterion `gp` bench of several source trees side by side, in one run, with ratios.

    python3 bench/gp/side_by_side.py before=/tmp/gz-before main=/tmp/gz-main branch=.
    FILTER='vfe|exact/' ROUNDS=2 python3 bench/gp/side_by_side.py ...

Each NAME=TREE is a checkout of this repository (a `git worktree` or a `git archive` copy of a
commit). The bench of every tree is built first (release, `cargo bench --no-run`, with one
shared CARGO_TARGET_DIR so that the dependencies are compiled once), then the bench executables
run one after another, ROUNDS times in turn (so that a change of load hits every tree alike),
each with its own criterion baseline in a temporary CRITERION_HOME. Printed: each bench's median
per tree (the best round's) and its ratio to the first tree's.
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
TARGET = os.path.abspath(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")))
FILTER = os.environ.get("FILTER", "vfe|exact/")
ROUNDS = int(os.environ.get("ROUNDS", "2"))
CRITERION_ARGS = ["--warm-up-time", "1", "--measurement-time", "3", "--noplot"]


def build(tree):
    """Builds the tree's `gp` bench; returns its executable. The crate's sources are touched
    first: cargo names a workspace member's artifacts without its absolute path, so two trees
    share one bench executable in a shared target directory, and a `git archive` copy carries
    its commit's (older) modification times, which cargo would take for "up to date"."""
    for dirpath, _, files in os.walk(os.path.join(tree, "crates", "gazemap-gp")):
        for f in files:
            if f.endswith(".rs") or f == "Cargo.toml":
                os.utime(os.path.join(dirpath, f))
    out = subprocess.run(
        ["cargo", "bench", "-p", "gazemap-gp", "--bench", "gp", "--no-run",
         "--message-format=json"],
        cwd=tree, check=True, capture_output=True, text=True,
        env={**os.environ, "CARGO_TARGET_DIR": TARGET},
    ).stdout
    exes = [m["executable"] for m in map(json.loads, out.splitlines())
            if m.get("reason") == "compiler-artifact" and m.get("executable")
            and m["target"]["name"] == "gp"]
    if not exes:
        sys.exit(f"{tree}: no `gp` bench executable built")
    return exes[-1]


def medians(home, baseline):
    """{full bench id: median seconds} of one baseline under CRITERION_HOME `home`."""
    found = {}
    for dirpath, dirnames, _ in os.walk(home):
        if os.path.basename(dirpath) == baseline and "estimates.json" in os.listdir(dirpath):
            with open(os.path.join(dirpath, "benchmark.json")) as f:
                full_id = json.load(f)["full_id"]
            with open(os.path.join(dirpath, "estimates.json")) as f:
                found[full_id] = json.load(f)["median"]["point_estimate"] * 1e-9
    return found


def main():
    specs = [a.split("=", 1) for a in sys.argv[1:]]
    if not specs or any(len(s) != 2 for s in specs):
        sys.exit(__doc__)
    tmp = tempfile.mkdtemp(prefix="gp-side-by-side-")
    try:
        exes = {}
        for name, tree in specs:
            print(f"building {name} ({tree})", file=sys.stderr)
            exe = os.path.join(tmp, f"gp-{name}")
            shutil.copy(build(os.path.abspath(tree)), exe)
            exes[name] = exe
        home = os.path.join(tmp, "criterion")
        with open("/proc/loadavg") as f:
            print(f"load average before: {' '.join(f.read().split()[:3])}")
        for r in range(ROUNDS):
            for name, _ in specs:
                print(f"round {r + 1}: {name}", file=sys.stderr)
                subprocess.run(
                    [exes[name], "--bench", *CRITERION_ARGS, "--save-baseline", f"{name}-{r}",
                     FILTER],
                    check=True, stdout=subprocess.DEVNULL,
                    env={**os.environ, "CRITERION_HOME": home},
                )
        with open("/proc/loadavg") as f:
            print(f"load average after: {' '.join(f.read().split()[:3])}")
        best = {}
        for name, _ in specs:
            rounds = [medians(home, f"{name}-{r}") for r in range(ROUNDS)]
            best[name] = {b: min(rd[b] for rd in rounds if b in rd) for b in rounds[0]}
        first = specs[0][0]
        names = [n for n, _ in specs]
        print("| bench | " + " | ".join(names) + " | "
              + " | ".join(f"{n} / {first}" for n in names[1:]) + " |")
        print("| --- |" + " ---: |" * (2 * len(names) - 1))
        for b in sorted(best[first]):
            t = [best[n].get(b, float("nan")) for n in names]
            cells = [f"{v * 1e3:.2f} ms" if v >= 1e-3 else f"{v * 1e6:.2f} µs" for v in t]
            ratios = [f"{v / t[0]:.3f}" for v in t[1:]]
            print(f"| {b} | " + " | ".join(cells + ratios) + " |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
