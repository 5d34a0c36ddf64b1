"""Figure files (scenes/paper/*.toml): a base scene, a list of members, seeds.

A figure file is a small TOML document (scenes/paper/README.md)::

    figure = "fig03_break"      # output name (PNG, report section)
    kind = "comminution"        # how a member is run and what is recorded
    title = "..."
    seeds = [1, 2, 3]
    [base]                      # a complete scene, schema v1 (docs/scenes.md)
    [record]                    # what to record (depends on kind)
    [quick]                     # "table.key" = value overrides for --quick
    [[member]]                  # one simulation per member and seed
    name = "..."
    "table.key" = value         # overrides of the base scene
    quick = { "table.key" = value }   # further overrides for --quick

A member's scene is the base with its overrides, then (in --quick) the file's
[quick] overrides and the member's own, then ``lattice.seed``; each is
validated by the engine's parser before anything runs.
"""

from __future__ import annotations

import copy
import glob
import os
from dataclasses import dataclass, field

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

from ..scene import validate_scene

KINDS = ("comminution", "cycles", "boxcount", "column")


@dataclass
class Member:
    name: str
    scene: dict           # validated, canonical, seed filled in
    seed: int


@dataclass
class Figure:
    path: str
    figure: str
    kind: str
    title: str
    seeds: list
    record: dict
    code: object = None   # its module's plot, rows and explanation (paper.FigureCode)
    members: list = field(default_factory=list)   # one list of Member (one per seed) per member name

    @property
    def names(self):
        return [ms[0].name for ms in self.members]


def _set(scene: dict, dotted: str, value, where: str):
    parts = dotted.split(".")
    if len(parts) != 2:
        raise ValueError(f"{where}: override key {dotted!r} must be 'table.key'")
    table, key = parts
    scene.setdefault(table, {})
    if not isinstance(scene[table], dict):
        raise ValueError(f"{where}: {table!r} is not a table")
    scene[table][key] = copy.deepcopy(value)


def load_figure(path: str, quick: bool = False) -> Figure:
    """Read a figure file and build every member's validated scene."""
    with open(path, "rb") as f:
        doc = tomllib.load(f)
    where = os.path.basename(path)
    for key in ("figure", "kind", "base", "member"):
        if key not in doc:
            raise ValueError(f"{where}: missing {key!r}")
    unknown = set(doc) - {"figure", "kind", "title", "seeds", "base", "record", "quick", "member"}
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
    if doc["kind"] not in KINDS:
        raise ValueError(f"{where}: kind must be one of {KINDS} (got {doc['kind']!r})")
    seeds = [int(s) for s in doc.get("seeds", [1, 2, 3])]
    if len(seeds) < 1:
        raise ValueError(f"{where}: seeds must not be empty")
    from .paper import code_for   # here, not at the top: the figure modules import the runners

    fig = Figure(path=path, figure=doc["figure"], kind=doc["kind"], title=doc.get("title", doc["figure"]),
                 seeds=seeds, record=dict(doc.get("record", {})), code=code_for(doc["figure"], doc["kind"], where))
    for k, m in enumerate(doc["member"]):
        m = dict(m)
        name = m.pop("name", f"member {k}")
        mquick = m.pop("quick", {})
        scene = copy.deepcopy(doc["base"])
        for key, v in m.items():
            _set(scene, key, v, f"{where} member {name!r}")
        if quick:
            for key, v in doc.get("quick", {}).items():
                _set(scene, key, v, f"{where} [quick]")
            for key, v in mquick.items():
                _set(scene, key, v, f"{where} member {name!r} quick")
            if mquick:   # say so in the name, which labels panels and report rows
                name += " (quick: " + ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in mquick.items()) + ")"
        runs = []
        for seed in seeds:
            sc = copy.deepcopy(scene)
            sc["lattice"]["seed"] = seed
            try:
                sc = validate_scene(sc)
            except ValueError as e:
                raise ValueError(f"{where} member {name!r}: {e}") from None
            runs.append(Member(name=name, scene=sc, seed=seed))
        fig.members.append(runs)
    return fig


def figure_files(folder: str):
    files = sorted(glob.glob(os.path.join(folder, "*.toml")))
    if not files:
        raise FileNotFoundError(f"no figure files (*.toml) in {folder!r}")
    return files
