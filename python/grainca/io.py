"""Reading grainca output files (docs/output.md).

A file written by the ``grainca`` executable is HDF5 with netCDF dimension
scales: ``grainca.open(path)`` gives its contents as numpy arrays, and
``.to_xarray()`` (or ``xarray.open_dataset(path, engine="h5netcdf")``) as an
xarray Dataset with coordinates ``time``, ``z``, ``x``, ``size`` and
``snapshot_time``. Needs h5py; xarray and h5netcdf only for ``to_xarray``.
"""

from __future__ import annotations

import builtins
import os
import zlib
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Union

import numpy as np

from . import _core

PathLike = Union[str, "os.PathLike[str]"]

FORMAT = "grainca"
FORMAT_VERSION = 1


def _h5py():
    try:
        import h5py
    except ImportError as e:  # pragma: no cover - h5py is in the io and test extras
        raise ImportError("reading grainca files needs h5py: pip install 'grainca[io]'") from e
    return h5py


def resolve(path: PathLike) -> str:
    """The file that holds ``path``'s data: the file itself, or, while its run is
    unfinished, the latest checkpoint in ``path + ".run/"``."""
    path = os.fspath(path)
    run = path + ".run"
    if os.path.isdir(run):
        for name in ("checkpoint.h5", "checkpoint_prev.h5"):
            p = os.path.join(run, name)
            if os.path.isfile(p):
                try:
                    _read(p)
                except ValueError:
                    continue  # a damaged latest checkpoint: the executable falls back too
                return p
        raise ValueError(f"{run}: holds no readable checkpoint")
    if os.path.exists(path):
        return path
    raise FileNotFoundError(f"no grainca file {path!r} (nor a run directory {run!r} with a checkpoint)")


def _attr(f, name, where):
    if name not in f.attrs:
        raise ValueError(f"{where}: attribute {name} is missing")
    v = f.attrs[name]
    if isinstance(v, bytes):
        v = v.decode()
    if isinstance(v, np.generic):
        v = v.item()
    return v


@dataclass
class Output:
    """The contents of a grainca file. Array names follow the file's datasets."""

    path: str
    status: str                 #: "complete" or "checkpoint"
    grainca_version: str
    scene_text: str             #: the canonical scene (TOML)
    scene: Dict[str, Any]       #: the same, as a dict
    seed: int
    dt: float
    steps: int                  #: engine steps of the lattice
    lattice_time: float
    cycles_done: int
    crushes: int
    segregation_swaps: int
    mixing_swaps: int
    segregation_substeps: int   #: segregation sub-steps so far (docs/model.md)
    record_every_steps: int     #: 0 for scenes with [cycles] (one record per cycle)
    time: np.ndarray            #: (time,) model time of each record
    step: np.ndarray            #: (time,)
    cycle: np.ndarray           #: (time,)
    mean_size: np.ndarray       #: (time, z) row means
    grading: np.ndarray         #: (time, z, size) cells per size bin
    size: np.ndarray            #: (size,) upper bin edges
    z: np.ndarray               #: (z,) row centres
    lattice: np.ndarray         #: (z, x) at lattice_time
    snapshot_time: np.ndarray   #: (snapshot_time,)
    snapshot_step: np.ndarray   #: (snapshot_time,)
    counters: Dict[str, np.ndarray] = field(default_factory=dict)  #: crushes etc. per record

    def snapshot(self, k: int) -> np.ndarray:
        """Snapshot ``k`` (``(z, x)``), read from the file. In a checkpoint the
        snapshots' data are still in the run directory and read as NaN."""
        with _h5py().File(self.path, "r") as f:
            return f["snapshots"][k]

    @property
    def snapshots(self) -> np.ndarray:
        """All snapshots, ``(snapshot_time, z, x)`` (read from the file)."""
        with _h5py().File(self.path, "r") as f:
            return f["snapshots"][...]

    def cdf(self) -> np.ndarray:
        """``F_i(size[k])`` per record: the fraction of each row's cells with size
        <= ``size[k]``, ``(time, z, size)``."""
        return np.cumsum(self.grading, axis=2) / float(self.lattice.shape[1])

    def _repr_html_(self) -> str:
        """A summary table for notebooks."""
        from ._html import table

        sc = self.scene
        rules = [r for r in ("comminution", "segregation", "mixing", "cycles") if r in sc] or ["none"]
        rows = [("file", self.path), ("status", self.status), ("scene", sc.get("description") or ""),
                ("lattice", f"{sc['lattice']['nz']} &times; {sc['lattice']['nx']} (z &times; x), "
                            f"seed {self.seed}", True),
                ("rules", ", ".join(rules)),
                ("progress", f"step {self.steps}, t = {self.lattice_time:g}"
                             + (f" of {sc['time']['end']:g}" if sc["time"].get("end") is not None else "")
                             + (f", cycles {self.cycles_done}" if "cycles" in sc else "")),
                ("records", f"{len(self.time)} (mean_size, grading on {len(self.size)} size bins)"),
                ("snapshots", ", ".join(f"t = {t:g}" for t in self.snapshot_time) or "none"),
                ("events", f"{self.crushes} crushes, {self.segregation_swaps} segregation swaps, "
                           f"{self.mixing_swaps} mixing swaps"),
                ("written by", f"grainca {self.grainca_version}")]
        return table("grainca output", rows)

    def to_xarray(self):
        """The file as an ``xarray.Dataset`` (loaded into memory), with coordinates."""
        import xarray as xr

        with xr.open_dataset(self.path, engine="h5netcdf") as ds:
            return ds.load()


def open(path: PathLike) -> Output:  # noqa: A001 - grainca.open, like h5py.File / xarray.open_dataset
    """Read a grainca output file (or an unfinished run's latest checkpoint).

    Raises ``FileNotFoundError`` if there is no such file and ``ValueError`` if
    it is not a readable grainca file (truncated, corrupt, another format), or
    if a run directory's checkpoint is from another scene than the run's.
    """
    p = resolve(path)
    out = _read(p)
    scene_toml = os.path.join(os.path.dirname(p), "scene.toml")
    if p != os.fspath(path) and os.path.isfile(scene_toml):
        with builtins.open(scene_toml, encoding="utf-8") as f:
            run_scene = _core.parse_stored_scene(f.read())
        diff = scene_difference(run_scene, out.scene)
        if diff:
            raise ValueError(f"{p} is from another scene than {scene_toml} ({diff} differs)")
    return out


def _read(p: str) -> Output:
    h5py = _h5py()
    try:
        f = h5py.File(p, "r")
    except OSError as e:
        raise ValueError(f"{p}: not a readable HDF5 file ({e})") from None
    try:
        with f:
            return _read_open(f, p)
    except (KeyError, OSError) as e:  # HDF5's metadata checksums, among others
        raise ValueError(f"{p}: cannot read its metadata, damaged ({e})") from None


def strings_crc32(f) -> int:
    """CRC-32 over "path\\0name\\0value\\0" of every variable-length string attribute of
    the root ("/") and of the objects linked from it, sorted by (path, name): the same
    number io/hdf5.hpp's strings_crc32 writes."""
    import h5py

    items = []
    objects = [("/", f)] + [(name, f[name]) for name in f]
    for path, obj in objects:
        for name in obj.attrs:
            t = obj.attrs.get_id(name).get_type()
            if isinstance(t, h5py.h5t.TypeStringID) and t.is_variable_str():
                value = obj.attrs[name]
                value = value.encode() if isinstance(value, str) else bytes(value)
                items.append((path.encode() + b"\0" + name.encode(), value))
    items.sort()
    return zlib.crc32(b"".join(k + b"\0" + v + b"\0" for k, v in items))


def _read_open(f, p: str) -> Output:
    if f.attrs.get("format") not in (FORMAT, FORMAT.encode()):
        raise ValueError(f"{p}: an HDF5 file, but not one written by grainca")
    fv = _attr(f, "format_version", p)
    if fv != FORMAT_VERSION:
        raise ValueError(f"{p}: format_version {fv} is not one this grainca reads ({FORMAT_VERSION})")
    scene_text = _attr(f, "scene", p)
    # Files after 0.1.0 carry the scene's CRC-32 (0.1.0 files do not).
    if "scene_crc32" in f.attrs and int(f.attrs["scene_crc32"]) != zlib.crc32(scene_text.encode()):
        raise ValueError(f"{p}: attribute scene does not match its checksum scene_crc32 (the file is damaged)")
    # Files since 0.2.0 also carry the CRC-32 of all their variable-length string
    # attributes (io/hdf5.hpp, strings_crc32), which HDF5 keeps without a checksum.
    if "strings_crc32" in f.attrs and int(f.attrs["strings_crc32"]) != strings_crc32(f):
        raise ValueError(f"{p}: its string attributes do not match their checksum strings_crc32 (the file is damaged)")
    read = {}
    for k in ("time", "step", "cycle", "mean_size", "grading", "size", "z", "lattice", "snapshot_time",
              "snapshot_step", "crushes", "segregation_swaps", "mixing_swaps"):
        if k not in f:
            raise ValueError(f"{p}: not a complete grainca file (dataset /{k} is missing)")
        try:
            read[k] = f[k][...]  # HDF5 checks each chunk's Fletcher-32 checksum
        except OSError as e:
            raise ValueError(f"{p}: dataset /{k} cannot be read, damaged ({e})") from None
    scene = _core.parse_stored_scene(scene_text)
    steps = int(_attr(f, "steps", p))
    if "segregation_substeps" in f.attrs:
        substeps = int(_attr(f, "segregation_substeps", p))
        if "segregation_substeps" not in f:
            raise ValueError(f"{p}: not a complete grainca file (dataset /segregation_substeps is missing)")
        try:
            read["segregation_substeps"] = f["segregation_substeps"][...]
        except OSError as e:
            raise ValueError(f"{p}: dataset /segregation_substeps cannot be read, damaged ({e})") from None
    else:
        # grainca 0.1.0 never split a step: one sub-step per step with segregation on
        seg = _segregation_on(scene)
        substeps = steps if seg else 0
        read["segregation_substeps"] = read["step"].astype(np.uint64) * np.uint64(seg)
    out = Output(
        path=p, status=_attr(f, "status", p), grainca_version=_attr(f, "grainca_version", p),
        scene_text=scene_text, scene=scene, seed=int(_attr(f, "seed", p)),
        dt=float(_attr(f, "dt", p)), steps=steps,
        lattice_time=float(_attr(f, "lattice_time", p)), cycles_done=int(_attr(f, "cycles_done", p)),
        crushes=int(_attr(f, "crushes", p)), segregation_swaps=int(_attr(f, "segregation_swaps", p)),
        mixing_swaps=int(_attr(f, "mixing_swaps", p)), segregation_substeps=substeps,
        record_every_steps=int(_attr(f, "record_every_steps", p)),
        time=read["time"], step=read["step"], cycle=read["cycle"], mean_size=read["mean_size"],
        grading=read["grading"], size=read["size"], z=read["z"], lattice=read["lattice"],
        snapshot_time=read["snapshot_time"], snapshot_step=read["snapshot_step"],
        counters={k: read[k] for k in ("crushes", "segregation_swaps", "mixing_swaps", "segregation_substeps")},
    )
    _check_consistency(out, continuum=f.attrs.get("model") in ("continuum", b"continuum"))
    return out


def _check_consistency(o: Output, continuum: bool = False) -> None:
    """The attributes against the data and the series against itself, as the
    executable checks them (io/output.hpp, check_consistency). A continuum file
    (docs/continuum.md, section 11) has no cells: its /grading holds expected cells
    (float64) and its /lattice is NaN, so those two checks become: every row's grading
    sums to N_x (to rounding), the lattice is NaN; its times are the ones solved for."""
    p, sc = o.path, o.scene
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]

    def bad(what):
        raise ValueError(f"{p}: {what} (the file is damaged or was edited)")

    nt, nb = len(o.time), len(o.size)
    if o.lattice.shape != (nz, nx):
        bad(f"/lattice is {o.lattice.shape[0]} x {o.lattice.shape[1]}, but the scene has lattice.nz = {nz}, "
            f"lattice.nx = {nx}")
    if nt < 1 or nb < 1:
        bad("the time series or the size bins are empty")
    per_record = {"step": o.step, "cycle": o.cycle, **o.counters}
    for k, x in per_record.items():
        if x.shape != (nt,):
            bad(f"/{k} does not have one value per record")
    if o.mean_size.shape != (nt, nz) or o.grading.shape != (nt, nz, nb) or o.z.shape != (nz,):
        bad("/mean_size, /grading or /z does not fit the scene and the series")
    if o.snapshot_step.shape != o.snapshot_time.shape:
        bad("/snapshot_step does not have one value per snapshot")
    if o.dt != sc["time"]["dt"] or o.seed != sc["lattice"]["seed"]:
        bad("attribute dt or seed does not match the scene")
    if continuum:
        if not np.allclose(o.grading.sum(axis=2), nx, rtol=1e-9, atol=0) or not np.all(np.isnan(o.lattice)):
            bad("a continuum file's /grading does not hold lattice.nx expected cells per row, or its /lattice "
                "is not NaN")
        return
    if o.lattice_time != o.steps * o.dt:
        bad("attribute lattice_time is not steps * dt")
    if np.any(o.time != o.step * o.dt) or np.any(o.snapshot_time != o.snapshot_step * o.dt):
        bad("/time or /snapshot_time is not the step * dt")
    if any(np.any(x[1:] < x[:-1]) for x in per_record.values()):
        bad("a step or counter of the series decreases")
    if np.any(o.grading.sum(axis=2) != nx):
        bad("/grading does not count lattice.nx cells in every row of every record")
    last = {"crushes": o.crushes, "segregation_swaps": o.segregation_swaps, "mixing_swaps": o.mixing_swaps,
            "segregation_substeps": o.segregation_substeps}
    if o.step[-1] >= o.steps:
        # The lattice is the state of the last record (a state that no longer changes).
        if any(int(o.counters[k][-1]) != v for k, v in last.items()):
            bad("the attributes steps and the counters do not match the last record")
        edges = np.searchsorted(o.size, o.lattice, side="left").clip(max=nb - 1)
        grading = np.stack([np.bincount(row, minlength=nb) for row in edges])
        if not np.array_equal(grading, o.grading[-1]):
            bad("/lattice does not have the grading of the last record of /grading")
    elif o.status != "checkpoint" or any(int(o.counters[k][-1]) > v for k, v in last.items()):
        bad("attribute steps is after the last record of a complete file, or a counter is behind it")


def _segregation_on(scene: Dict[str, Any]) -> bool:
    """The engine's Scene::segregation_on(): the rule is present, k_s > 0 and N_z > 1."""
    seg = scene.get("segregation")
    return bool(seg) and seg["k_s"] > 0 and scene["lattice"]["nz"] > 1


def scene_difference(a: Dict[str, Any], b: Dict[str, Any], prefix: str = "") -> Optional[str]:
    """The first key at which two canonical scene dicts differ, ignoring time.end."""
    keys = sorted(set(a) | set(b))
    for k in keys:
        key = f"{prefix}.{k}" if prefix else k
        if key == "time.end":
            continue
        if k not in a or k not in b:
            return key
        u, v = a[k], b[k]
        if isinstance(u, dict) and isinstance(v, dict):
            d = scene_difference(u, v, key)
            if d:
                return d
        elif u != v:
            return key
    return None
