"""Write a continuum solution in the engine's output layout (docs/output.md, docs/continuum.md s. 11).

Touches the compiled engine (``_core``) for the scene's canonical text and the counters a
reader requires; imports nothing of the solver (a result arrives as an object).

The file has every dataset and attribute ``grainca.open`` reads, with dimension scales so
xarray (h5netcdf) opens it with coordinates. What a continuum has no counterpart for:

- ``grading`` holds the *expected* cells per bin, ``N_x`` times the volume fraction
  (float64), so ``Output.cdf()`` is the continuum's F at the bin edges;
- ``lattice`` and ``snapshots`` have the engine's shapes but no cells: they read as NaN
  (an unwritten dataset with a NaN fill value, which costs no space);
- ``step`` is ``round(time / dt)`` of the scene's dt and the event counters are zero;
- with [flow] (docs/flow.md), the station axis of a channel's file before z, and the tallies
  ``outflow_grading`` and ``inflow_grading`` in expected cells (float64) too, their values at
  the last time as ``lattice_outflow_grading`` and ``lattice_inflow_grading``.

Attributes ``model = "continuum"`` and ``form`` say what wrote it. The file is built in
memory, then written aside and renamed into place (_durable.py), so a failed write (a full
disk) leaves no half file and is one ``OSError`` naming it. HDF5 itself never meets the
failure: closing a file whose write failed crashes HDF5 1.10 (h5py's "Can't decrement id
ref count", then a segmentation fault).
"""

from __future__ import annotations

import os

import numpy as np

from .. import __version__, _core, _durable
from ..io import COUNTERS, FORMAT, FORMAT_VERSION


def _scale(f, name, data, long_name, **attrs):
    d = f.create_dataset(name, data=data)
    d.make_scale(name)
    d.attrs["long_name"] = long_name
    for k, v in attrs.items():
        d.attrs[k] = v
    return d


def _tallies(result, edges, t, zs, ss):
    """A channel's tallies as (name, data, dims, long_name, units): what has left the last
    station and entered the first by each time, and at the last time (the engine's state at
    lattice_time), in expected cells of each row and size bin."""
    out, inflow = result.outflow_grading(edges), result.inflow_grading(edges)
    what = {"outflow": "left the last station (the outflow, the deposit)", "inflow": "entered the first station"}
    for name, data in (("outflow", out), ("inflow", inflow)):
        yield (f"{name}_grading", data, (t, zs, ss), f"expected cells of the row in each size bin that have "
               f"{what[name]} since time 0, by the record", "1")
        yield (f"lattice_{name}_grading", data[-1], (zs, ss), f"/{name}_grading at lattice_time", "1")


def write_result(result, path) -> str:
    """Write ``result`` (a ContinuumResult) to ``path``; returns the path."""
    import h5py

    path = os.fspath(path)
    sc = result.scene
    nx = int(sc["lattice"]["nx"])
    nz = result.z.size
    if nz != sc["lattice"]["nz"]:
        raise ValueError(f"the result has {nz} rows but the scene {sc['lattice']['nz']}: the output layout "
                         "is the scene's rows (solve with nz = None)")
    dt = float(sc["time"]["dt"])
    edges = result.size_edges()
    grading = result.grading(edges) * nx
    nc = 0 if result.station is None else int(result.station.size)
    steps = np.rint(result.t / dt).astype(np.int64)
    text = _core.scene_text(sc)
    # The core driver without a backing store: the file lives in memory (its lattice and
    # snapshots are unwritten fill values, so it is the size of the series) until its
    # image is written to the aside file with plain file I/O.
    with _durable.aside(path) as tmp:
        with h5py.File(tmp, "w", driver="core", backing_store=False) as f:
            a = f.attrs
            a["format"], a["format_version"] = FORMAT, FORMAT_VERSION
            a["grainca_version"], a["status"], a["scene"] = __version__, "complete", text
            a["seed"], a["dt"] = int(sc["lattice"]["seed"]), dt
            a["steps"], a["lattice_time"], a["cycles_done"] = int(steps[-1]), float(result.t[-1]), 0
            # No events in a continuum: every counter a reader requires is 0 (the others, as
            # segregation_substeps, take the value their rule gives a file without them).
            required = [c for c in COUNTERS if _core.counter_if_absent(c["name"], sc, 0) is None]
            for c in required:
                a[c["name"]] = np.uint64(0)
            a["record_every_steps"] = int(steps[1] - steps[0]) if steps.size > 1 else 0
            a["title"] = sc.get("description", "")
            a["source"] = f"grainca {__version__} continuum ({result.form})"
            a["model"], a["form"] = "continuum", result.form
            if nc:
                a["stations"] = np.int64(nc)
            a["Conventions"] = "CF-1.8"
            # The CF attributes of the engine's file (io/run_file.hpp): units "1" or the
            # scene's [units], one time axis (cartesian_axis), the bins' bounds.
            u = {q: sc.get("units", {}).get(q) or "1" for q in ("H", "time", "size")}
            t = _scale(f, "time", result.t, "model time of the record", units=u["time"], cartesian_axis="T")
            zs = _scale(f, "z", result.z, "height of the row centre, (i + 1/2) / nz", units=u["H"], axis="Z",
                        positive="up")
            xs = _scale(f, "x", np.arange(nx, dtype=np.int64), "column index j (a continuum has no columns)",
                        units="1", axis="X")
            ss = _scale(f, "size", edges, "upper edge of the grading bin; bin k holds sizes in "
                                          "(size[k-1], size[k]], bin 0 (0, size[0]]", units=u["size"],
                        bounds="size_bounds")
            nv = f.create_dataset("nv", data=np.zeros(2))
            nv.make_scale("This is a netCDF dimension but not a netCDF variable.         2")
            st = _scale(f, "snapshot_time", np.zeros(0), "model time of the snapshot", units=u["time"])
            # A channel's (docs/flow.md): the stations' distances down the slope, as the
            # engine writes them, and the datasets per station have that axis before z.
            rows = (zs,)
            if nc:
                dx = float(sc["flow"]["dx"])
                cs = _scale(f, "station", (np.arange(nc) + 0.5) * dx, "distance of the station's centre down "
                            "the slope over the layer depth H, (c + 1/2) dx", units=u["H"], positive="down the slope")
                rows = (cs, zs)
            bounds = np.stack([np.concatenate([[0.0], edges[:-1]]), edges], axis=1)
            for name, data, dims, long_name, units in (
                    ("step", steps, (t,), "round(time / dt) of the scene's dt", "1"),
                    ("cycle", np.zeros(steps.size, np.int64), (t,), "cycles of crushing completed", "1"),
                    *((c["name"], np.zeros(steps.size, np.uint64), (t,), c["long_name"] + " (none: a continuum)", "1")
                      for c in required),
                    ("mean_size", result.mean_size, (t, *rows), "row mean grainsize sbar_i(t)", u["size"]),
                    ("grading", grading, (t, *rows, ss), "expected cells of the row in each size bin (nx times "
                                                      "the volume fraction); F_i(size[k]) = cumsum(grading)[k] / nx", "1"),
                    ("size_bounds", bounds, (ss, nv), "lower and upper edge of the grading bin", None),
                    ("snapshot_step", np.zeros(0, np.int64), (st,), "engine step of the snapshot", "1"),
                    *(_tallies(result, edges, t, zs, ss) if nc else ())):
                d = f.create_dataset(name, data=data)
                d.attrs["long_name"] = long_name
                if units is not None:   # a bounds variable has its coordinate's units (CF 7.1)
                    d.attrs["units"] = units
                for k, dim in enumerate(dims):
                    d.dims[k].attach_scale(dim)
            f["mean_size"].attrs["cell_methods"] = "area: mean (comment: over the nx cells of the row)"
            per = (nc,) if nc else ()
            lat = f.create_dataset("lattice", shape=(*per, nz, nx), dtype="f8", fillvalue=np.nan,
                                   chunks=(*(1 for _ in per), 1, min(nx, 1 << 16)))
            lat.attrs["long_name"] = "no cells in a continuum: NaN"
            lat.attrs["units"] = u["size"]
            lat.attrs["time"] = float(result.t[-1])
            for k, dim in enumerate((*rows, xs)):
                lat.dims[k].attach_scale(dim)
            snap = f.create_dataset("snapshots", shape=(0, *per, nz, nx), dtype="f8", fillvalue=np.nan,
                                    chunks=(1, *(1 for _ in per), 1, min(nx, 1 << 16)), maxshape=(None, *per, nz, nx))
            snap.attrs["long_name"] = "no cells in a continuum"
            for k, dim in enumerate((st, *rows, xs)):
                snap.dims[k].attach_scale(dim)
            f.flush()
            image = f.id.get_file_image()
        with open(tmp, "wb") as out:
            out.write(image)
    return path
