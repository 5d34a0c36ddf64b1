"""Reading grainca output files (docs/output.md).

A file written by the ``grainca`` executable is HDF5 with netCDF dimension
scales: ``grainca.open(path)`` gives its contents as numpy arrays, and
``.to_xarray()`` (or ``xarray.open_dataset(path, engine="h5netcdf")``) as an
xarray Dataset with coordinates ``time``, ``z``, ``x``, ``size`` and
``snapshot_time``. Needs h5py; xarray and h5netcdf only for ``to_xarray``.

A flow scene's file ([flow], docs/flow.md) has a ``station`` axis before ``z``, as
its datasets have: ``mean_size`` is ``(time, station, z)``, ``grading`` ``(time,
station, z, size)``, ``lattice`` ``(station, z, x)``; ``station`` holds the distance
of each station down the slope and ``outflow_grading`` / ``inflow_grading`` ``(time,
z, size)`` what has left the last station (the deposit) and entered the first.
``Output.stations`` is 0 for a closed column, whose arrays have no station axis.
"""

from __future__ import annotations

import builtins
import os
import stat
import warnings
import zlib
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Union

import numpy as np

from . import _core

PathLike = Union[str, "os.PathLike[str]"]

# The file format and the event counters come from the engine (io/format.hpp and the
# rule registry, rule.hpp), so that the readers and the writer cannot disagree.
FORMAT = _core.format_name
FORMAT_VERSION = _core.format_version
#: The event counters of every rule, in the file's order: dicts with name, long_name,
#: words (as messages say it), per_step and rule (its scene table).
COUNTERS = _core.counters


def _h5py():
    try:
        import h5py
    except ImportError as e:  # pragma: no cover - h5py is in the io and test extras
        raise ImportError("reading grainca files needs h5py: pip install 'grainca[io]'") from e
    return h5py


class CheckpointWarning(UserWarning):
    """The latest checkpoint of an unfinished run cannot be read; the previous one is shown."""


def regular_file(path: str) -> None:
    """Refuses what is not a regular file before anything opens it (opening a FIFO waits
    for a writer for ever, a device never ends): ``ValueError`` naming it."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise FileNotFoundError(f"no grainca file {path!r}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot be read ({e.strerror})") from None
    if not stat.S_ISREG(mode):
        kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else
                "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a socket" if stat.S_ISSOCK(mode)
                else "not a file")
        raise ValueError(f"{path}: not a regular file ({kind}), so not a grainca file")


def resolve(path: PathLike) -> str:
    """The file that holds ``path``'s data: the file itself, or, while its run is
    unfinished, the latest checkpoint in ``path + ".run/"`` (the previous one, with a
    :class:`CheckpointWarning`, if the latest cannot be read, as ``grainca info`` says)."""
    path = os.fspath(path)
    run = path + ".run"
    if os.path.isdir(run):
        ck = os.path.join(run, "checkpoint.h5")
        damaged = None
        for name in ("checkpoint.h5", "checkpoint_prev.h5"):
            p = os.path.join(run, name)
            if os.path.isfile(p):
                try:
                    _read(p)
                except ValueError as e:
                    damaged = e   # a damaged latest checkpoint: the executable falls back too
                    continue
                if p != ck and damaged is not None:
                    # grainca info's words (cpp/app/commands.hpp), and why
                    warnings.warn(f"{ck} cannot be read; showing the previous checkpoint ({damaged})",
                                  CheckpointWarning, stacklevel=3)
                return p
        raise ValueError(f"{run}: holds no readable checkpoint" + (f": {damaged}" if damaged else ""))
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


@dataclass(repr=False)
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
    totals: Dict[str, int]      #: every counter of the lattice's state, by name (COUNTERS)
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
    counters: Dict[str, np.ndarray] = field(default_factory=dict)  #: every counter per record, by name
    model: str = "ca"           #: "ca" (the engine's run) or "continuum" (docs/continuum.md, section 11)
    form: str = ""              #: the continuum's closure ("ca" or "paper"); "" for a run
    # A flow scene's ([flow], docs/flow.md); None for a closed column. Then mean_size is
    # (time, station, z), grading (time, station, z, size), lattice (station, z, x).
    station: Optional[np.ndarray] = None          #: (station,) distance of each station's centre down the slope
    outflow_grading: Optional[np.ndarray] = None  #: (time, z, size) cells that have left the last station
    inflow_grading: Optional[np.ndarray] = None   #: (time, z, size) cells that have entered the first
    lattice_outflow_grading: Optional[np.ndarray] = None  #: (z, size) the outflow's tally at lattice_time
    lattice_inflow_grading: Optional[np.ndarray] = None   #: (z, size) the inflow's tally at lattice_time

    @property
    def stations(self) -> int:
        """The channel's stations ``N_c`` (``flow.stations``), 0 for a closed column."""
        return 0 if self.station is None else len(self.station)

    def _shape_words(self) -> str:
        sc = self.scene
        cells = f"{sc['lattice']['nz']} x {sc['lattice']['nx']} cells"
        if self.stations:
            return f"{self.stations} station{'s' if self.stations > 1 else ''} of {cells}"
        return cells

    def __repr__(self) -> str:
        """A summary, as xarray's: what the file is and the shape of each array, not the arrays."""
        sc = self.scene
        rules = [r for r in (*_core.rules, "cycles") if r in sc] or ["none"]
        end = sc["time"].get("end")
        what = (f"continuum (form {self.form}), "
                + (f"{self.stations} stations of {sc['lattice']['nz']} rows" if self.stations else
                   f"{sc['lattice']['nz']} rows") if self.model == "continuum"
                else f"{self._shape_words()}, seed {self.seed}")
        arrays = ", ".join(f"{k} {tuple(np.shape(getattr(self, k)))}" for k in
                           ("time", "mean_size", "grading", "size", "z", "lattice", "snapshot_time",
                            *(("station", "outflow_grading", "inflow_grading") if self.stations else ())))
        lines = [f"<grainca.Output {self.path!r}>",
                 f"  status:    {self.status}, written by grainca {self.grainca_version}",
                 f"  scene:     {sc.get('description') or '(no description)'}: {what}; {', '.join(rules)}",
                 f"  progress:  step {self.steps}, t = {self.lattice_time:g}" + (f" of {end:g}" if end is not None else "")
                 + (f", cycles {self.cycles_done}" if "cycles" in sc else ""),
                 f"  records:   {len(self.time)}, on {len(self.size)} size bins",
                 "  snapshots: " + (", ".join(f"t = {t:g}" for t in self.snapshot_time) or "none"),
                 f"  events:    {events(self.totals)}",
                 f"  arrays:    {arrays}; counters {', '.join(self.counters)}"]
        return "\n".join(lines)

    def __getattr__(self, name: str):
        # out.crushes, out.segregation_swaps, ...: the counters of the registry
        totals = self.__dict__.get("totals")
        if totals is not None and name in totals:
            return totals[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def snapshot(self, k: int) -> np.ndarray:
        """Snapshot ``k`` (``(z, x)``; ``(station, z, x)`` for a flow scene), read from the file. In a checkpoint the
        snapshots' data are still in the run directory and read as NaN. A damaged
        chunk (its Fletcher-32 checksum) is a ``ValueError`` naming the file and
        the dataset."""
        n = len(self.snapshot_time)
        if not -n <= k < n:
            raise IndexError(f"{self.path}: snapshot {k} of {n}")
        return _read_dataset(self.path, "snapshots", k)

    @property
    def snapshots(self) -> np.ndarray:
        """All snapshots, ``(snapshot_time, z, x)`` (``(snapshot_time, station, z, x)`` for a
        flow scene; read from the file)."""
        return _read_dataset(self.path, "snapshots", Ellipsis)

    def cdf(self) -> np.ndarray:
        """``F_i(size[k])`` per record: the fraction of each row's cells with size
        <= ``size[k]``, ``(time, z, size)`` (``(time, station, z, size)`` for a flow scene)."""
        return np.cumsum(self.grading, axis=-1) / float(self.lattice.shape[-1])

    def outflow_cdf(self) -> np.ndarray:
        """The deposit's grading: ``F(size[k])`` of all the cells that have left the last
        station by each record (every row together), ``(time, size)``; NaN before any
        has left. ``ValueError`` for a closed column (no outflow)."""
        if self.outflow_grading is None:
            raise ValueError(f"{self.path}: a closed column (no [flow]) has no outflow")
        counts = np.cumsum(self.outflow_grading.sum(axis=1), axis=-1).astype(float)
        total = counts[:, -1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(total > 0, counts / np.where(total > 0, total, 1), np.nan)

    def _repr_html_(self) -> str:
        """A summary table for notebooks."""
        from ._html import table

        sc = self.scene
        rules = [r for r in (*_core.rules, "cycles") if r in sc] or ["none"]
        rows = [("file", self.path), ("status", self.status), ("scene", sc.get("description") or ""),
                ("lattice", (f"{self.stations} stations of " if self.stations else "")
                 + f"{sc['lattice']['nz']} &times; {sc['lattice']['nx']} (z &times; x), seed {self.seed}", True),
                ("rules", ", ".join(rules)),
                ("progress", f"step {self.steps}, t = {self.lattice_time:g}"
                             + (f" of {sc['time']['end']:g}" if sc["time"].get("end") is not None else "")
                             + (f", cycles {self.cycles_done}" if "cycles" in sc else "")),
                ("records", f"{len(self.time)} (mean_size, grading on {len(self.size)} size bins)"),
                ("snapshots", ", ".join(f"t = {t:g}" for t in self.snapshot_time) or "none"),
                ("events", events(self.totals)),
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


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())


def open_hdf5(p: str):
    """An HDF5 file opened for reading, after refusing what is not a regular file;
    ``ValueError`` naming it if HDF5 cannot open it."""
    regular_file(p)
    try:
        return _h5py().File(p, "r")
    except (OSError, RuntimeError) as e:
        raise ValueError(f"{p}: not an HDF5 file, or a damaged one ({_one_line(e)})") from None


# What h5py raises for damaged metadata: OSError (checksums), KeyError (a name that no
# longer resolves), RuntimeError ("Link iteration failed": a damaged group index).
_DAMAGE = (KeyError, OSError, RuntimeError)


def _read_dataset(p: str, name: str, where):
    """``/name[where]`` of file ``p``; damage is a ValueError naming both."""
    with open_hdf5(p) as f:
        try:
            d = f[name]
            if where is Ellipsis:
                _fits_in_memory(p, f"dataset /{name} is", d.size * d.dtype.itemsize)
            return d[where]
        except _DAMAGE as e:
            raise ValueError(f"{p}: dataset /{name} cannot be read, damaged ({_one_line(e)})") from None


def _available_memory() -> Optional[int]:
    """Bytes of memory this process could have (Linux's MemAvailable; else physical), or None."""
    try:
        with builtins.open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def _fits_in_memory(p: str, what: str, nbytes: int) -> None:
    """Refuses (ValueError) to read ``nbytes`` of ``what`` if the memory cannot hold them."""
    free = _available_memory()
    if free is not None and nbytes > free:
        raise ValueError(f"{p}: {what} {nbytes / 2**30:.3g} GiB, more than the {free / 2**30:.3g} GiB of memory "
                         "available")


def _read(p: str) -> Output:
    f = open_hdf5(p)
    try:
        with f:
            return _read_open(f, p)
    except _DAMAGE as e:  # HDF5's metadata checksums, among others
        raise ValueError(f"{p}: cannot read its metadata, damaged ({_one_line(e)})") from None


def strings_crc32(f) -> int:
    """CRC-32 over "path\\0name\\0value\\0" of every variable-length string attribute of
    the root ("/") and of the objects linked from it, sorted by (path, name), where a
    dataset of strings (a sweep index's) counts as the attribute "" of its path whose
    value is its strings joined by "\\0": the same number io/hdf5.hpp's strings_crc32
    writes."""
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
        if path != "/" and isinstance(obj, h5py.Dataset):
            t = obj.id.get_type()
            if isinstance(t, h5py.h5t.TypeStringID) and t.is_variable_str():
                values = [v.encode() if isinstance(v, str) else bytes(v) for v in np.ravel(obj[...])]
                items.append((path.encode() + b"\0", b"\0".join(values)))
    items.sort()
    return zlib.crc32(b"".join(k + b"\0" + v + b"\0" for k, v in items))


def check_sweep_index(path: PathLike) -> str:
    """Checks that ``path`` is a sweep's index (``grainca sweep``'s ``DIR/index.h5``)
    whose strings match their checksum ``strings_crc32`` (indexes of grainca 0.2.0 have
    none and are taken as they are): the member names, status and errors read from it
    are then the ones written. Raises ``ValueError`` naming the file. Returns the path."""
    p = os.fspath(path)
    try:
        with open_hdf5(p) as f:   # a FIFO or a device is refused before it is opened
            fmt = f.attrs.get("format")
            if fmt not in (_core.sweep_format_name, _core.sweep_format_name.encode()):
                raise ValueError(f"{p}: not a sweep's index")
            if "strings_crc32" in f.attrs and int(f.attrs["strings_crc32"]) != strings_crc32(f):
                raise ValueError(f"{p}: its strings do not match their checksum strings_crc32 (the file is damaged)")
    except _DAMAGE as e:  # HDF5's metadata checksums, among others
        raise ValueError(f"{p}: cannot read the sweep's index, damaged ({_one_line(e)})") from None
    return p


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
    scene = _core.parse_stored_scene(scene_text)
    steps = int(_attr(f, "steps", p))
    # A counter newer than the file (segregation_substeps in grainca 0.1.0's) takes the
    # value its rule gives such a file; any other is required (as io/run_file.hpp reads).
    absent = {c["name"]: _core.counter_if_absent(c["name"], scene, 0) is not None and c["name"] not in f.attrs
              for c in COUNTERS}
    nc = stations_of(scene)
    if nc and ("stations" not in f.attrs or _attr(f, "stations", p) != nc):
        raise ValueError(f"{p}: attribute stations does not match the scene's flow.stations = {nc} (the file is "
                         "damaged or was edited)")
    if not nc and "station" in f:
        raise ValueError(f"{p}: a /station dimension in a file whose scene has no [flow] (the file is damaged or "
                         "was edited)")
    names = ("time", "step", "cycle", "mean_size", "grading", "size", "z", "lattice", "snapshot_time",
             "snapshot_step", *(c["name"] for c in COUNTERS if not absent[c["name"]]), *(_FLOW if nc else ()))
    for k in names:
        if k not in f:
            raise ValueError(f"{p}: not a complete grainca file (dataset /{k} is missing)")
    # Sizes before reading: what a dataset declares must fit the scene, the series, the
    # bytes the file stores for it and the memory (a hostile /time of 2^40 values).
    continuum = f.attrs.get("model") in ("continuum", b"continuum")
    _check_shapes(p, scene, {k: f[k].shape for k in names})
    total = 0
    for k in names:
        # a continuum's /lattice has no cells: all fill value (NaN), nothing stored
        total += _check_stored(p, k, f[k], fill=continuum and k == "lattice")
    _fits_in_memory(p, "its series and lattice are", total)
    read = {}
    for k in names:
        try:
            read[k] = f[k][...]  # HDF5 checks each chunk's Fletcher-32 checksum
        except _DAMAGE as e:
            raise ValueError(f"{p}: dataset /{k} cannot be read, damaged ({_one_line(e)})") from None
    totals = {}
    for c in COUNTERS:
        name = c["name"]
        if absent[name]:
            if name in f:
                raise ValueError(f"{p}: /{name} without its attribute (the file is damaged or was edited)")
            totals[name] = _core.counter_if_absent(name, scene, steps)
            read[name] = np.array([_core.counter_if_absent(name, scene, int(n)) for n in read["step"]], np.uint64)
        else:
            totals[name] = int(_attr(f, name, p))
    out = Output(
        path=p, status=_attr(f, "status", p), grainca_version=_attr(f, "grainca_version", p),
        scene_text=scene_text, scene=scene, seed=int(_attr(f, "seed", p)),
        dt=float(_attr(f, "dt", p)), steps=steps,
        lattice_time=float(_attr(f, "lattice_time", p)), cycles_done=int(_attr(f, "cycles_done", p)),
        totals=totals, record_every_steps=int(_attr(f, "record_every_steps", p)),
        time=read["time"], step=read["step"], cycle=read["cycle"], mean_size=read["mean_size"],
        grading=read["grading"], size=read["size"], z=read["z"], lattice=read["lattice"],
        snapshot_time=read["snapshot_time"], snapshot_step=read["snapshot_step"],
        counters={c["name"]: read[c["name"]] for c in COUNTERS},
        model="continuum" if f.attrs.get("model") in ("continuum", b"continuum") else "ca",
        form=str(_attr(f, "form", p)) if "form" in f.attrs else "",
        **({k: read[k] for k in _FLOW} if nc else {}),
    )
    _check_consistency(out, continuum=out.model == "continuum")
    return out


# Deflate packs at most 1032 bytes into one (zlib's technical overview): a compressed
# dataset declaring more than that per stored byte has data that is not in the file.
_MAX_DEFLATE_RATIO = 1032
_NOT_COMPRESSING = (2, 3)   # HDF5's shuffle and Fletcher-32 filters (H5Zpublic.h)


def _check_stored(p: str, name: str, d, fill: bool = False) -> int:
    """The bytes dataset ``d`` declares, refused (ValueError) if the file does not store
    them: an uncompressed dataset stores at least its values, a compressed one at least
    1/1032 of them. ``fill``: a dataset that is all fill value by design (stores nothing)."""
    nbytes = int(np.prod(d.shape, dtype=object)) * d.dtype.itemsize
    if fill or nbytes == 0:
        return nbytes
    stored = d.id.get_storage_size()
    plist = d.id.get_create_plist()
    compressed = any(plist.get_filter(i)[0] not in _NOT_COMPRESSING for i in range(plist.get_nfilters()))
    if nbytes > stored * (_MAX_DEFLATE_RATIO if compressed else 1):
        raise ValueError(f"{p}: dataset /{name} declares {' x '.join(map(str, d.shape))} values "
                         f"({nbytes:,} bytes) but the file stores {stored:,} bytes of it (damaged, or not "
                         f"written by grainca)")
    return nbytes


#: A flow scene's datasets beyond a closed column's (docs/flow.md, "Output").
_FLOW = ("station", "outflow_grading", "inflow_grading", "lattice_outflow_grading", "lattice_inflow_grading")


def stations_of(scene: Dict[str, Any]) -> int:
    """The stations of a scene's files: ``flow.stations``, or 0 without ``[flow]`` (a
    closed column: no station axis), as the engine's io::file_stations."""
    return int(scene["flow"]["stations"]) if "flow" in scene else 0


def _check_shapes(p: str, sc: Dict[str, Any], shapes: Dict[str, tuple]) -> None:
    """The datasets' declared shapes against the scene and each other, before any is read."""
    nz, nx = sc["lattice"]["nz"], sc["lattice"]["nx"]
    nc = stations_of(sc)
    st = (nc,) if nc else ()   # a flow scene's station axis, before z

    def bad(what):
        raise ValueError(f"{p}: {what} (the file is damaged or was edited)")

    lat = shapes["lattice"]
    if lat != (*st, nz, nx):
        bad(f"/lattice is {' x '.join(map(str, lat))}, but the scene has "
            + (f"flow.stations = {nc}, " if nc else "") + f"lattice.nz = {nz}, lattice.nx = {nx}")
    for k in ("time", "size", "snapshot_time"):
        if len(shapes[k]) != 1:
            bad(f"/{k} is not one-dimensional")
    nt, nb = shapes["time"][0], shapes["size"][0]
    if nt < 1 or nb < 1:
        bad("the time series or the size bins are empty")
    for k in ("step", "cycle", *(c["name"] for c in COUNTERS)):
        if k in shapes and shapes[k] != (nt,):
            bad(f"/{k} does not have one value per record")
    if shapes["mean_size"] != (nt, *st, nz) or shapes["grading"] != (nt, *st, nz, nb) or shapes["z"] != (nz,):
        bad("/mean_size, /grading or /z does not fit the scene and the series")
    if nc:
        if shapes["station"] != (nc,):
            bad(f"/station does not hold the scene's flow.stations = {nc} stations")
        for k in ("outflow_grading", "inflow_grading"):
            if shapes[k] != (nt, nz, nb):
                bad(f"/{k} does not fit the scene and the series")
        for k in ("lattice_outflow_grading", "lattice_inflow_grading"):
            if shapes[k] != (nz, nb):
                bad(f"/{k} does not fit the scene and the size bins")
    if shapes["snapshot_step"] != shapes["snapshot_time"]:
        bad("/snapshot_step does not have one value per snapshot")


def _check_consistency(o: Output, continuum: bool = False) -> None:
    """The attributes against the data and the series against itself (the shapes were
    checked before reading, _check_shapes), then the executable's own check
    (io/consistency.hpp, through _core). A continuum file
    (docs/continuum.md, section 11) has no cells: its /grading holds expected cells
    (float64) and its /lattice is NaN, so those two checks become: every row's grading
    sums to N_x (to rounding), the lattice is NaN; its times are the ones solved for. A
    continuum channel's tallies are expected cells too: they never decrease, each row's
    outflow equals its inflow (what moves down a row leaves it at the end), and the last
    record's are the tallies at lattice_time (to rounding)."""
    p, sc = o.path, o.scene
    nx = sc["lattice"]["nx"]

    def bad(what):
        raise ValueError(f"{p}: {what} (the file is damaged or was edited)")

    if o.dt != sc["time"]["dt"] or o.seed != sc["lattice"]["seed"]:
        bad("attribute dt or seed does not match the scene")
    if o.stations and not np.array_equal(o.station, (np.arange(o.stations) + 0.5) * sc["flow"]["dx"]):
        bad("/station is not the stations' distances (c + 1/2) flow.dx")
    if continuum:
        if not np.allclose(o.grading.sum(axis=-1), nx, rtol=1e-9, atol=0) or not np.all(np.isnan(o.lattice)):
            bad("a continuum file's /grading does not hold lattice.nx expected cells per row, or its /lattice "
                "is not NaN")
        if o.stations:
            out, inflow = o.outflow_grading, o.inflow_grading
            # Sums of m_i(n) times volume fractions that sum to 1: equal to rounding.
            tol = 1e-9 * max(1.0, float(np.abs(inflow).max(initial=0.0)))
            if (np.diff(out, axis=0) < -tol).any() or (np.diff(inflow, axis=0) < -tol).any() or \
                    (out < -tol).any() or (inflow < -tol).any():
                bad("a continuum channel's /outflow_grading or /inflow_grading decreases")
            if not np.allclose(out.sum(axis=-1), inflow.sum(axis=-1), rtol=1e-9, atol=tol) or \
                    not np.array_equal(o.lattice_outflow_grading, out[-1]) or \
                    not np.array_equal(o.lattice_inflow_grading, inflow[-1]):
                bad("a continuum channel's tallies do not balance (each row's outflow is its inflow) or the "
                    "lattice_*_grading are not the last record's")
        return
    if o.lattice_time != o.steps * o.dt:
        bad("attribute lattice_time is not steps * dt")
    # The rest is the executable's own check (io/consistency.hpp), through _core.
    _core.check_consistency(
        path=p, scene_text=o.scene_text, status=o.status, steps=o.steps, cycles_done=o.cycles_done,
        record_every=o.record_every_steps, totals=o.totals, time=o.time, step=o.step, cycle=o.cycle,
        counters=o.counters, mean_size=o.mean_size, grading=o.grading, size=o.size,
        snapshot_time=o.snapshot_time, snapshot_step=o.snapshot_step, lattice=o.lattice,
        **({k: getattr(o, k) for k in _FLOW if k != "station"} if o.stations else {}))


def events(totals: Dict[str, int]) -> str:
    """The per-event counters as a message says them: "12 crushes, 3 segregation swaps, ...";
    one that files hold only with its rule's table ([flow]'s) only when it counted some."""
    return ", ".join(f"{totals[c['name']]} {c['words']}" for c in COUNTERS
                     if not c["per_step"] and not (c["only_with_table"] and not totals[c["name"]]))


def scene_difference(a: Dict[str, Any], b: Dict[str, Any]) -> Optional[str]:
    """The first key at which two scenes differ, ignoring time.end (None if none): the
    engine's io::scene_difference, which the executable's resume uses too."""
    return _core.scene_difference(a, b) or None
