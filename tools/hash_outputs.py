"""Same bits, old engine against new: run a set of scenes with one grainca executable and
hash every dataset and attribute of every file it writes, then compare two such tables.

    python tools/hash_outputs.py hash EXE OUTDIR [SCENE.toml ...] > new.json
    python tools/hash_outputs.py compare old.json new.json    # exit 1 where any differs

The hashes are of contents, not bytes: HDF5 object references are resolved to the names
they point at (their addresses differ from run to run). The built-in scenes take every
path of segregation (the dense 32- and 16-bit layouts, the event layout, row, x- and
z-neighbour means, both conversions, sub-steps on and off, steps split into sub-steps),
with comminution and mixing beside it, cycles of crushing, and a run resumed with
`resume --end` on another thread count; the scenes named on the command line are run
as they are. A refactoring that must not change the bits (docs/model.md) shows it here.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import h5py
import numpy as np

BASE = """schema = 1
[lattice]
nz = {nz}
nx = {nx}
seed = {seed}
[time]
dt = {dt}
end = {end}
"""

SCENES = {
    # dense 32-bit words, row means, sub-steps (k_s large enough to split most steps)
    "dense32": BASE.format(nz=24, nx=300, seed=3, dt=0.002, end=0.6) + """
[initial]
kind = "bidisperse"
small = 0.5
large = 1.0
fraction_small = 0.5
[segregation]
k_s = 60.0
draws = "dense"
[rates]
draw_bits = 32
[output]
every = 0.05
snapshots = [0.0, 0.3, 0.6]
""",
    # dense 16-bit half-words, row means, sub-steps, all three rules, checkpoints
    "dense16": BASE.format(nz=30, nx=257, seed=5, dt=0.0025, end=1.0) + """
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[segregation]
k_s = 40.0
draws = "dense"
[mixing]
D = 0.005
[output]
every = 0.05
checkpoint_every = 0.25
snapshots = [0.0, 0.5, 1.0]
""",
    # the event layout (the default draws), row means, sub-steps, inclined shear, all three rules
    "events_inclined": BASE.format(nz=40, nx=400, seed=7, dt=0.0025, end=1.5) + """
[shear]
profile = "inclined"
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
k_b = 1.0
beta = 0.2
[segregation]
k_s = 30.0
[mixing]
D = 0.005
[output]
every = 0.05
snapshots = [0.0, 0.75, 1.5]
""",
    # x-neighbour means, the literal conversion, sub-steps
    "xneigh_literal": BASE.format(nz=20, nx=200, seed=11, dt=0.002, end=0.5) + """
[initial]
kind = "bidisperse"
small = 0.3
large = 1.0
fraction_small = 0.4
[segregation]
k_s = 20.0
mean = "x-neighbours"
[rates]
conversion = "literal"
[output]
every = 0.05
""",
    # z-neighbour means, the strict mode (no sub-steps), calibrated, 32-bit, with mixing
    "zneigh_strict": BASE.format(nz=22, nx=150, seed=13, dt=0.002, end=0.5) + """
[initial]
kind = "powerlaw"
alpha = -1.5
[segregation]
k_s = 2.0
mean = "z-neighbours"
substeps = "off"
[mixing]
D = 0.01
[rates]
draw_bits = 32
[output]
every = 0.05
""",
    # row means, the strict mode, the literal conversion, 16-bit
    "row_strict_literal": BASE.format(nz=26, nx=330, seed=17, dt=0.002, end=0.8) + """
[initial]
kind = "bidisperse"
small = 0.5
large = 1.0
fraction_small = 0.5
[segregation]
k_s = 3.0
substeps = "off"
[rates]
conversion = "literal"
[output]
every = 0.05
""",
    # cycles of crushing (a closed system: no segregation in it)
    "cycles": """schema = 1
[lattice]
nz = 1
nx = 2000
seed = 19
[time]
dt = 0.05
[initial]
kind = "powerlaw"
alpha = -2.0
[comminution]
beta = 0.1
[cycles]
count = 4
""",
}
# (name, scene, first end, later end): run to the first end on 2 threads, resume to the later on 1
RESUMED = ("events_resumed", "events_inclined", "0.75", "1.5")


def value_bytes(f: h5py.File, value) -> bytes:
    """A dataset's or attribute's value as bytes, references as the names they point at."""
    if isinstance(value, h5py.Reference):
        return b"ref:" + (f[value].name.encode() if value else b"null")
    if isinstance(value, (bytes, str)):
        return value.encode() if isinstance(value, str) else value
    if isinstance(value, np.void) or (isinstance(value, np.ndarray) and value.dtype.names):
        rows = np.atleast_1d(value)
        return b"|".join(b",".join(value_bytes(f, row[n]) for n in rows.dtype.names) for row in rows.ravel())
    a = np.asarray(value)
    if a.dtype.kind == "O":
        return b"|".join(value_bytes(f, x) for x in a.ravel())
    return str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()


def file_hash(path: str) -> dict:
    """sha256 (16 hex digits) of every object's name, attributes and data, in name order;
    and of the file's bytes (a run writes no timestamps, so these agree too, unless the
    HDF5 library or the write sequence changed)."""
    h = hashlib.sha256()
    datasets = attributes = 0
    with h5py.File(path, "r") as f:
        names = [""]
        f.visit(names.append)
        for name in sorted(names):
            obj = f[name] if name else f
            h.update(b"obj:" + name.encode())
            for k in sorted(obj.attrs.keys()):
                h.update(b"attr:" + k.encode() + b"=" + value_bytes(f, obj.attrs[k]))
                attributes += 1
            if isinstance(obj, h5py.Dataset):
                h.update(b"data:" + str(obj.dtype).encode() + str(obj.shape).encode() + value_bytes(f, obj[()]))
                datasets += 1
    with open(path, "rb") as fh:
        raw = hashlib.sha256(fh.read()).hexdigest()[:16]
    return {"hash": h.hexdigest()[:16], "bytes": raw, "datasets": datasets, "attributes": attributes}


def run(cmd: list) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if r.returncode:
        sys.exit(f"{' '.join(cmd)}: exit {r.returncode}\n{r.stderr}")


def hash_all(exe: str, out: str, extra: list) -> dict:
    scenes = dict(SCENES)
    for p in extra:
        scenes[os.path.splitext(os.path.basename(p))[0]] = open(p, encoding="utf-8").read()
    name, base, first, later = RESUMED
    scenes[name] = SCENES[base].replace(f"end = {later}\n", f"end = {first}\n", 1)
    for n, text in scenes.items():
        d = os.path.join(out, n)
        os.makedirs(d, exist_ok=True)
        with open(os.path.join(d, "scene.toml"), "w", encoding="utf-8") as fh:
            fh.write(text)
        run([exe, "run", os.path.join(d, "scene.toml"), "-o", os.path.join(d, "run.h5"), "--threads", "2", "--force", "-q"])
    run([exe, "resume", os.path.join(out, name, "run.h5"), "--end", later, "--threads", "1", "-q"])
    table = {}
    for n in scenes:
        d = os.path.join(out, n)
        for root, _, files in sorted(os.walk(d)):
            for fn in sorted(files):
                if fn.endswith(".h5"):
                    p = os.path.join(root, fn)
                    table[os.path.relpath(p, out)] = file_hash(p)
    return table


def compare(old: dict, new: dict) -> int:
    differ = bytes_differ = 0
    print(f"{'file':28} {'datasets':>8} {'attrs':>6}  {'old':16}  {'new':16}  bytes")
    for k in sorted(set(old) | set(new)):
        a, b = old.get(k, {}), new.get(k, {})
        same = a.get("hash") == b.get("hash") and a.get("hash") is not None
        same_bytes = a.get("bytes") == b.get("bytes") and a.get("bytes") is not None
        differ += not same
        bytes_differ += not same_bytes
        print(f"{k:28} {b.get('datasets', a.get('datasets', 0)):>8} {b.get('attributes', a.get('attributes', 0)):>6}  "
              f"{a.get('hash', '-'):16}  {b.get('hash', '-'):16}  {'same' if same_bytes else 'differ'}"
              f"{'' if same else '  CONTENTS DIFFER'}")
    print(f"{len(set(old) | set(new))} files: contents differ in {differ}, bytes in {bytes_differ}")
    return 1 if differ else 0


def main() -> int:
    if len(sys.argv) >= 4 and sys.argv[1] == "hash":
        json.dump(hash_all(sys.argv[2], sys.argv[3], sys.argv[4:]), sys.stdout, indent=1)
        print()
        return 0
    if len(sys.argv) == 4 and sys.argv[1] == "compare":
        with open(sys.argv[2], encoding="utf-8") as a, open(sys.argv[3], encoding="utf-8") as b:
            return compare(json.load(a), json.load(b))
    sys.exit(__doc__)


if __name__ == "__main__":
    sys.exit(main())
