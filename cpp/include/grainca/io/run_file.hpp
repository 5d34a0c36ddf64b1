// The output file (docs/output.md): one HDF5 layout for a finished run and for a
// checkpoint. Both hold the scene, the lattice with the engine's Progress, and the
// time series so far; a finished file adds the snapshots. Every dimension is a
// netCDF dimension scale, so xarray (engine="h5netcdf") opens it with coordinates.
// Also a run directory's snapshot files.
#pragma once

#include "../scene.hpp"
#include "../simulation.hpp"
#include "../version.hpp"
#include "blocks.hpp"
#include "consistency.hpp"
#include "format.hpp"
#include "grading.hpp"
#include "hdf5.hpp"
#include "scene_compare.hpp"
#include "series.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fcntl.h>
#include <optional>
#include <string>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

namespace grainca::io {

namespace detail {

template <class T>
h5::Handle series_var(hid_t f, const std::string& name, const std::vector<T>& v, hid_t time_scale,
                      const std::string& units, const std::string& long_name) {
    h5::Handle d = h5::write_dataset(f, name, {static_cast<hsize_t>(v.size())}, v.data());
    h5::attach(d, time_scale, 0, name);
    if (!units.empty()) h5::attr_string(d, "units", units);
    h5::attr_string(d, "long_name", long_name);
    return d;
}

// CF attributes of a coordinate variable: its units ("1": the model's quantities are
// dimensionless, time in the model's time unit, heights in units of the layer depth H,
// sizes in the initial size scale; a scene's [units] says what those are, as "0.1 m")
// and the axis it is (X, Z; "" for none). Each coordinate has its long_name already;
// no standard name fits a model time or a grainsize, so none is given.
inline void cf_coordinate(hid_t d, const std::string& units, const std::string& axis) {
    h5::attr_string(d, "units", units);
    if (!axis.empty()) h5::attr_string(d, "axis", axis);
}

// The model's time as a coordinate. CF's axis T needs a calendar date ("s since
// 2000-01-01"), which a model time has not, so `time` says its axis the older way
// (cartesian_axis, which cf-xarray reads); snapshot_time says none, so that exactly one
// variable is the time axis (cf-xarray's ds.cf["T"]).
inline void cf_time(hid_t d, const std::string& units, bool axis) {
    h5::attr_string(d, "units", units);
    if (axis) h5::attr_string(d, "cartesian_axis", "T");
}

// The units of the model's three scales in a file: "1", or the scene's [units].
inline std::string units_or_one(const std::string& u) { return u.empty() ? "1" : u; }

// size_bounds(size, nv): each grading bin's lower and upper edge (CF bounds of the
// coordinate size); bin 0 is (0, size[0]]. nv is a dimension without a variable (the
// name netCDF-4 gives such a dimension scale).
inline void size_bounds(hid_t f, hid_t size_scale, const std::vector<double>& edges) {
    const hsize_t nb = edges.size();
    std::vector<double> b(2 * nb);
    for (hsize_t k = 0; k < nb; ++k) {
        b[2 * k] = k == 0 ? 0.0 : edges[k - 1];
        b[2 * k + 1] = edges[k];
    }
    const double zero[2] = {0, 0};
    h5::Handle nv = h5::write_dataset(f, "nv", {2}, zero);
    h5::make_scale(nv, "This is a netCDF dimension but not a netCDF variable.         2");
    h5::Handle d = h5::write_dataset(f, "size_bounds", {nb, 2}, b.data());
    h5::attach(d, size_scale, 0, "size_bounds");
    h5::attach(d, nv, 1, "size_bounds");
    h5::attr_string(d, "long_name", "lower and upper edge of the grading bin");  // its units are size's (CF 7.1)
    h5::attr_string(size_scale, "bounds", "size_bounds");
}

}  // namespace detail

// Writes `rf` (all but its lattice member) with `lattice` to `path`, created or
// truncated. A checkpoint lists the snapshots taken so far but leaves their data in
// the run directory: its /snapshots is unwritten and reads as NaN (the fill value).
// The caller makes the file durable and puts it in place (durable.hpp).
inline void write_run_file(const std::string& path, const RunFile& rf, const RowsOut& lattice,
                           const SnapshotSource& snapshots = {}) {
    using namespace h5;
    quiet();
    const Scene& sc = rf.scene;
    const hsize_t nz = static_cast<hsize_t>(sc.lattice.nz), nx = static_cast<hsize_t>(sc.lattice.nx);
    const Series& se = rf.series;
    const hsize_t nt = se.size(), nb = se.bins(), ns = rf.snapshot_time.size();
    // A channel's data have a station dimension before z; a closed column's have none.
    const LatticeShape shape = lattice_shape(sc);
    const hsize_t nc = static_cast<hsize_t>(shape.stations);
    auto with_stations = [nc](std::vector<hsize_t> dims, std::size_t at) {
        if (nc > 0) dims.insert(dims.begin() + static_cast<std::ptrdiff_t>(at), nc);
        return dims;
    };
    const std::string u_time = detail::units_or_one(sc.units.time), u_size = detail::units_or_one(sc.units.size),
                      u_H = detail::units_or_one(sc.units.H);

    WriteFile f(path);
    attr_string(f, "format", format_name);
    attr_scalar<std::int64_t>(f, "format_version", format_version);
    attr_string(f, "grainca_version", version());
    attr_string(f, "status", rf.status);
    attr_string(f, "scene", rf.scene_text);
    attr_scalar<std::uint32_t>(f, "scene_crc32", crc32(rf.scene_text));
    attr_scalar<std::int64_t>(f, "seed", static_cast<std::int64_t>(sc.lattice.seed));
    attr_scalar<double>(f, "dt", sc.time.dt);
    attr_scalar<std::int64_t>(f, "steps", rf.progress.steps);
    attr_scalar<double>(f, "lattice_time", static_cast<double>(rf.progress.steps) * sc.time.dt);
    attr_scalar<std::int64_t>(f, "cycles_done", rf.progress.cycles_done);
    const auto& counters = rule_registry().counters();
    for (std::size_t k = 0; k < counters.size(); ++k)
        if (counter_in_file(counters[k], sc)) attr_scalar<std::uint64_t>(f, counters[k].spec.name, rf.progress.counters[k]);
    attr_scalar<std::int64_t>(f, "record_every_steps", rf.record_every);
    attr_string(f, "title", sc.description.empty() ? "grainca run" : sc.description);
    attr_string(f, "source", std::string("grainca ") + version());
    // CF conventions: netCDF tools label the axes from the coordinates' attributes
    // (cf_coordinate below). Attributes only: no dataset's data depend on them.
    attr_string(f, "Conventions", "CF-1.8");
    if (nc > 0) attr_scalar<std::int64_t>(f, "stations", static_cast<std::int64_t>(nc));

    // Coordinates.
    std::vector<double> z(nz);
    for (hsize_t i = 0; i < nz; ++i) z[i] = row_centre(static_cast<Index>(i), sc.lattice.nz);
    Handle dz = write_dataset(f, "z", {nz}, z.data());
    make_scale(dz, "z");
    attr_string(dz, "long_name", "height of the row centre over the layer depth H, (i + 1/2) / nz");
    detail::cf_coordinate(dz, u_H, "Z");
    attr_string(dz, "positive", "up");
    std::vector<std::int64_t> x(nx);
    for (hsize_t j = 0; j < nx; ++j) x[j] = static_cast<std::int64_t>(j);
    Handle dx = write_dataset(f, "x", {nx}, x.data());
    make_scale(dx, "x");
    attr_string(dx, "long_name", "column index j (internal coordinate, periodic)");
    detail::cf_coordinate(dx, "1", "X");
    Handle dc;
    if (nc > 0) {
        // The distance of each station's centre down the slope, (c + 1/2) flow.dx.
        const double spacing = sc.params<Advection>()->dx;
        std::vector<double> at(nc);
        for (hsize_t c = 0; c < nc; ++c) at[c] = (static_cast<double>(c) + 0.5) * spacing;
        dc = write_dataset(f, "station", {nc}, at.data());
        make_scale(dc, "station");
        attr_string(dc, "long_name", "distance of the station's centre down the slope over the layer depth H, (c + 1/2) dx");
        detail::cf_coordinate(dc, u_H, "");
        attr_string(dc, "positive", "down the slope");
    }
    Handle dt = write_dataset(f, "time", {nt}, se.time.data(), Layout{{std::max<hsize_t>(nt, 1)}, false, false, true});
    make_scale(dt, "time");
    attr_string(dt, "long_name", "model time of the record, step * dt");
    detail::cf_time(dt, u_time, true);
    Handle dsz = write_dataset(f, "size", {nb}, se.edges.data());
    make_scale(dsz, "size");
    attr_string(dsz, "long_name", "upper edge of the grading bin; bin k holds sizes in (size[k-1], size[k]], bin 0 (0, size[0]]");
    detail::cf_coordinate(dsz, u_size, "");
    detail::size_bounds(f, dsz, se.edges);

    // Time series.
    // Counts are numbers: units "1".
    detail::series_var(f, "step", se.step, dt, "1", "engine step of the record");
    detail::series_var(f, "cycle", se.cycle, dt, "1", "cycles of crushing completed");
    for (std::size_t k = 0; k < counters.size(); ++k)
        if (counter_in_file(counters[k], sc))
            detail::series_var(f, counters[k].spec.name, se.counters[k], dt, "1", counters[k].spec.long_name);
    // attach(d, scale, k) for a variable whose dimension k is z, after a station dimension
    // if there is one.
    auto attach_z = [&](hid_t d, unsigned k, const std::string& what) {
        if (nc > 0) attach(d, dc, k++, what);
        attach(d, dz, k, what);
        return k + 1;
    };
    {
        Handle d = write_dataset(f, "mean_size", with_stations({nt, nz}, 1), se.mean_size.data());
        attach(d, dt, 0, "mean_size");
        attach_z(d, 1, "mean_size");
        attr_string(d, "long_name", "row mean grainsize sbar_i(t)");
        attr_string(d, "units", u_size);
        // Every cell is the same volume of material: the mean over the row's cells.
        attr_string(d, "cell_methods", "area: mean (comment: over the nx cells of the row)");
    }
    {
        const hsize_t cz = std::max<hsize_t>(1, std::min<hsize_t>(nz, (1 << 17) / nb));
        Handle d = write_dataset(f, "grading", with_stations({nt, nz, nb}, 1), se.grading.data(),
                                 Layout{nc > 0 ? std::vector<hsize_t>{1, 1, cz, nb} : std::vector<hsize_t>{1, cz, nb}, true, false, true});
        attach(d, dt, 0, "grading");
        attach(d, dsz, attach_z(d, 1, "grading"), "grading");
        attr_string(d, "long_name", "cells of the row in each size bin; F_i(size[k]) = cumsum(grading)[k] / nx");
        attr_string(d, "units", "1");
    }
    if (nc > 0) {
        // The tallies of a channel: what has left its last station (the deposit) and
        // entered its first by each record, so that volume balances in the file itself.
        const hsize_t cz = std::max<hsize_t>(1, std::min<hsize_t>(nz, (1 << 17) / nb));
        const std::pair<const char*, const std::vector<std::int64_t>*> tallies[2] = {
            {"outflow_grading", &se.outflow_grading}, {"inflow_grading", &se.inflow_grading}};
        for (const auto& [name, v] : tallies) {
            Handle d = write_dataset(f, name, {nt, nz, nb}, v->data(), Layout{{1, cz, nb}, true, false, true});
            attach(d, dt, 0, name);
            attach(d, dz, 1, name);
            attach(d, dsz, 2, name);
            attr_string(d, "long_name", std::string("cells of the row in each size bin that have ") +
                                            (v == &se.outflow_grading ? "left the last station (the outflow, the deposit)"
                                                                      : "entered the first station (the inflow)") +
                                            " since step 0, by the record");
            attr_string(d, "units", "1");
        }
        const std::pair<const char*, const std::vector<std::int64_t>*> now[2] = {{"lattice_outflow_grading", &rf.outflow_now},
                                                                                  {"lattice_inflow_grading", &rf.inflow_now}};
        for (const auto& [name, v] : now) {
            Handle d = write_dataset(f, name, {nz, nb}, v->data());
            attach(d, dz, 0, name);
            attach(d, dsz, 1, name);
            attr_string(d, "long_name", std::string("/") + (v == &rf.outflow_now ? "outflow" : "inflow") +
                                            "_grading at lattice_time (the state of /lattice)");
            attr_string(d, "units", "1");
        }
    }

    // The lattice the file ends on: the final state, or the checkpoint's.
    {
        Handle d = write_dataset<double>(f, "lattice", with_stations({nz, nx}, 0), nullptr,
                                         Layout{detail::lattice_chunk(nz, nx, nc > 0), true, true, false});
        write_lattice(d, {}, shape, lattice, "lattice");
        attach(d, dx, attach_z(d, 0, "lattice"), "lattice");
        attr_string(d, "long_name", "grainsize s[i, j] at lattice_time");
        attr_string(d, "units", u_size);
        attr_scalar<double>(d, "time", static_cast<double>(rf.progress.steps) * sc.time.dt);
    }

    // Snapshots.
    Handle dst = write_dataset(f, "snapshot_time", {ns}, rf.snapshot_time.data(),
                               Layout{{std::max<hsize_t>(ns, 1)}, false, false, true});
    make_scale(dst, "snapshot_time");
    attr_string(dst, "long_name", "model time of the snapshot");
    detail::cf_time(dst, u_time, false);
    {
        Handle d = write_dataset(f, "snapshot_step", {ns}, rf.snapshot_step.data(),
                                 Layout{{std::max<hsize_t>(ns, 1)}, false, false, true});
        attach(d, dst, 0, "snapshot_step");
        attr_string(d, "long_name", "engine step of the snapshot");
        attr_string(d, "units", "1");
    }
    {
        std::vector<hsize_t> chunk = detail::lattice_chunk(nz, nx, true);
        if (nc > 0) chunk.insert(chunk.begin(), 1);
        Handle d = write_dataset<double>(f, "snapshots", with_stations({ns, nz, nx}, 1), nullptr,
                                         Layout{chunk, true, true, true, true});
        attach(d, dst, 0, "snapshots");
        attach(d, dx, attach_z(d, 1, "snapshots"), "snapshots");
        attr_string(d, "long_name", "grainsize s[i, j] at snapshot_time");
        attr_string(d, "units", u_size);
        if (ns > 0 && snapshots)
            for (hsize_t k = 0; k < ns; ++k) {
                const LatticeReader snap = snapshots(k);
                write_lattice(d, {k}, shape, snap.rows(), "snapshots");
            }
    }
    attr_scalar<std::uint32_t>(f, "strings_crc32", strings_crc32(f, path));  // the last attribute written
    f.commit();
}

// Opens a grainca output file for reading, after the checks every reader makes (a
// regular, non-empty HDF5 file of this format and version, through the checked
// driver); every problem is a FileError naming the file.
inline h5::Handle open_run_file(const std::string& path) {
    using namespace h5;
    Handle f = open_for_reading(path);
    const htri_t has_format = H5Aexists(f, "format");
    if (has_format < 0) throw FileError(path + ": cannot read its attributes, damaged (" + last_error() + ")");
    const std::string format = has_format ? read_attr_string(f, "format", path) : "";
    if (format == sweep_format_name)
        throw FileError(path + ": a sweep's index, not a run's output (open it with xarray; docs/sweeps.md)");
    if (format == snapshot_format_name)
        throw FileError(path + ": one snapshot of a run in progress, not a run's output");
    if (format != format_name) throw FileError(path + ": an HDF5 file, but not one written by grainca");
    check_strings_crc32(f, path);
    const auto fv = read_attr_scalar<std::int64_t>(f, "format_version", path);
    if (fv != format_version)
        throw FileError(path + ": format_version " + std::to_string(fv) + " is not one this grainca (" + version() +
                        ") reads (it reads " + std::to_string(format_version) + ")");
    return f;
}

// A continuum solution written in this layout (python -m grainca --model continuum,
// docs/continuum.md section 11): attribute model = "continuum". It has no cells (its
// grading holds expected cells, float64), so it is described, never resumed.
inline bool is_continuum_file(hid_t f, const std::string& path) {
    return h5::has_attr(f, "model") && h5::read_attr_string(f, "model", path) == "continuum";
}

// What `grainca info` says of a continuum file: what wrote it, its scene and series.
struct ContinuumHead {
    std::string version, form, scene_text;
    std::vector<double> time, edges;
    long long nz = 0;
    long long stations = 0;  // a channel's ([flow]), 0 for a closed column
};
inline ContinuumHead read_continuum_head(const std::string& path) {
    using namespace h5;
    Handle f = open_run_file(path);
    ContinuumHead h;
    h.version = read_attr_string(f, "grainca_version", path);
    h.form = has_attr(f, "form") ? read_attr_string(f, "form", path) : "";
    h.scene_text = read_attr_string(f, "scene", path);
    h.time = read_dataset<double>(f, "time", {-1}, path);
    h.edges = read_dataset<double>(f, "size", {-1}, path);
    h.nz = static_cast<long long>(read_dataset<double>(f, "z", {-1}, path).size());
    if (has_attr(f, "stations")) h.stations = read_attr_scalar<std::int64_t>(f, "stations", path);
    return h;
}

namespace detail {

// Reads a file written by write_run_file, or, with `written`, checks that it holds
// exactly `written` (the state just written, whose series is compared a slab at a
// time, never copied: a run's series can take most of its memory). Every problem is
// a FileError naming the file.
inline RunFile read_or_check_run_file(const std::string& path, bool lattice, const RunFile* written) {
    using namespace h5;
    Handle f = open_run_file(path);
    if (is_continuum_file(f, path))
        throw FileError(path + ": a continuum solution (model = \"continuum\", python -m grainca --model continuum), not "
                        "a run: it has no cells to resume or run further (grainca info describes it, grainca.open reads it)");
    RunFile rf;
    rf.version = read_attr_string(f, "grainca_version", path);
    rf.status = read_attr_string(f, "status", path);
    if (rf.status != "complete" && rf.status != "checkpoint")
        throw FileError(path + ": unknown status \"" + rf.status + "\"");
    rf.scene_text = read_attr_string(f, "scene", path);
    // Files since 0.1.0 carry the CRC-32 of their scene (0.1.0 files do not: their
    // scene is checked by its parse and its canonical form only).
    if (has_attr(f, "scene_crc32") && read_attr_scalar<std::uint32_t>(f, "scene_crc32", path) != crc32(rf.scene_text))
        throw FileError(path + ": attribute scene does not match its checksum scene_crc32 (the file is damaged)");
    try {
        rf.scene = parse_stored_scene_text(rf.scene_text, path + " (attribute scene)");
    } catch (const SceneError& e) {
        throw FileError(path + ": its scene is not valid: " + e.what());
    }
    {
        const std::string key = non_canonical_key(rf.scene_text, rf.scene, path + " (attribute scene)");
        if (!key.empty()) throw FileError(path + ": its scene is not in canonical form (at " + key + ")");
    }
    const Scene& sc = rf.scene;
    if (read_attr_scalar<std::int64_t>(f, "seed", path) != static_cast<std::int64_t>(sc.lattice.seed))
        throw FileError(path + ": attribute seed does not match the scene's lattice.seed");
    rf.progress.steps = read_attr_scalar<std::int64_t>(f, "steps", path);
    rf.progress.cycles_done = read_attr_scalar<std::int64_t>(f, "cycles_done", path);
    // A counter newer than the file (segregation_substeps in grainca 0.1.0's) takes the
    // value its rule gives such a file (CounterSpec::if_absent); one that files hold only
    // with its rule's table is 0 without it (and required with it); any other is required.
    const auto& counters = rule_registry().counters();
    std::vector<bool> absent(counters.size(), false), not_in_file(counters.size(), false);
    for (std::size_t k = 0; k < counters.size(); ++k) {
        const CounterSpec& spec = counters[k].spec;
        not_in_file[k] = !counter_in_file(counters[k], sc);
        if (not_in_file[k] && has_link(f, spec.name))
            throw FileError(path + ": /" + spec.name + " in a file whose scene has no [" + rule_registry().rules()[counters[k].rule].table + "]");
        absent[k] = not_in_file[k] || (spec.if_absent && !has_attr(f, spec.name));
        rf.progress.counters[k] = not_in_file[k] ? 0
                                  : absent[k]    ? spec.if_absent(sc, rf.progress.steps)
                                                 : read_attr_scalar<std::uint64_t>(f, spec.name, path);
    }
    rf.record_every = read_attr_scalar<std::int64_t>(f, "record_every_steps", path);
    if (rf.progress.steps < 0 || rf.progress.cycles_done < 0 || rf.record_every < 0)
        throw FileError(path + ": negative step, cycle or record counts");

    const long long nz = sc.lattice.nz, nx = sc.lattice.nx;
    if (read_attr_scalar<double>(f, "dt", path) != sc.time.dt)
        throw FileError(path + ": attribute dt does not match the scene's time.dt");
    if (read_attr_scalar<double>(f, "lattice_time", path) != static_cast<double>(rf.progress.steps) * sc.time.dt)
        throw FileError(path + ": attribute lattice_time is not steps * dt");

    // A channel's data have a station dimension before z (nc stations); a closed column's none.
    const LatticeShape shape = lattice_shape(sc);
    const long long nc = shape.stations, rows = shape.rows();
    auto with_stations = [nc](std::vector<long long> dims, std::size_t at) {
        if (nc > 0) dims.insert(dims.begin() + static_cast<std::ptrdiff_t>(at), nc);
        return dims;
    };
    if (nc > 0 && (!has_attr(f, "stations") || read_attr_scalar<std::int64_t>(f, "stations", path) != nc))
        throw FileError(path + ": attribute stations does not match the scene's flow.stations");
    if (nc == 0 && has_link(f, "station")) throw FileError(path + ": a /station dimension in a file whose scene has no [flow]");

    Series& se = rf.series;
    if (written) {
        // What was meant to be written, attribute by attribute, then the data.
        auto differs = [&](const std::string& what) {
            throw FileError(path + ": " + what + " is not what was written");
        };
        if (rf.status != written->status || rf.scene_text != written->scene_text) differs("its status or scene");
        if (rf.progress.steps != written->progress.steps || rf.progress.cycles_done != written->progress.cycles_done ||
            !(rf.progress.counters == written->progress.counters) || rf.record_every != written->record_every)
            differs("its progress");
        const Series& w = written->series;
        const long long nt = static_cast<long long>(w.size()), nb = static_cast<long long>(w.bins());
        bool same = dataset_equals<double>(f, "time", {nt}, w.time, path) && dataset_equals<double>(f, "size", {nb}, w.edges, path) &&
                    dataset_equals<std::int64_t>(f, "step", {nt}, w.step, path) &&
                    dataset_equals<std::int64_t>(f, "cycle", {nt}, w.cycle, path);
        for (std::size_t k = 0; same && k < counters.size(); ++k)
            same = not_in_file[k] || dataset_equals<std::uint64_t>(f, counters[k].spec.name, {nt}, w.counters[k], path);
        same = same && dataset_equals<double>(f, "mean_size", with_stations({nt, nz}, 1), w.mean_size, path) &&
               dataset_equals<std::int64_t>(f, "grading", with_stations({nt, nz, nb}, 1), w.grading, path) &&
               (nc == 0 || (dataset_equals<std::int64_t>(f, "outflow_grading", {nt, nz, nb}, w.outflow_grading, path) &&
                            dataset_equals<std::int64_t>(f, "inflow_grading", {nt, nz, nb}, w.inflow_grading, path) &&
                            dataset_equals<std::int64_t>(f, "lattice_outflow_grading", {nz, nb}, written->outflow_now, path) &&
                            dataset_equals<std::int64_t>(f, "lattice_inflow_grading", {nz, nb}, written->inflow_now, path))) &&
               dataset_equals<double>(f, "snapshot_time", {-1}, written->snapshot_time, path) &&
               dataset_equals<std::int64_t>(f, "snapshot_step", {-1}, written->snapshot_step, path);
        if (!same) differs("its series");
    } else {
        se.time = read_dataset<double>(f, "time", {-1}, path);
        const long long nt = static_cast<long long>(se.time.size());
        if (nt < 1) throw FileError(path + ": the time series is empty");
        se.edges = read_dataset<double>(f, "size", {-1}, path);
        const long long nb = static_cast<long long>(se.edges.size());
        if (nb < 1 || !std::is_sorted(se.edges.begin(), se.edges.end()))
            throw FileError(path + ": /size must hold increasing bin edges");
        se.step = read_dataset<std::int64_t>(f, "step", {nt}, path);
        se.cycle = read_dataset<std::int64_t>(f, "cycle", {nt}, path);
        for (std::size_t k = 0; k < counters.size(); ++k) {
            const CounterSpec& spec = counters[k].spec;
            if (!absent[k]) {
                se.counters[k] = read_dataset<std::uint64_t>(f, spec.name, {nt}, path);
                continue;
            }
            if (not_in_file[k]) {
                se.counters[k].assign(se.step.size(), 0);
                continue;
            }
            if (has_link(f, spec.name)) throw FileError(path + ": /" + spec.name + " without its attribute");
            for (std::int64_t n : se.step) se.counters[k].push_back(spec.if_absent(sc, n));
        }
        se.mean_size = read_dataset<double>(f, "mean_size", with_stations({nt, nz}, 1), path);
        se.grading = read_dataset<std::int64_t>(f, "grading", with_stations({nt, nz, nb}, 1), path);
        if (nc > 0) {
            se.outflow_grading = read_dataset<std::int64_t>(f, "outflow_grading", {nt, nz, nb}, path);
            se.inflow_grading = read_dataset<std::int64_t>(f, "inflow_grading", {nt, nz, nb}, path);
            rf.outflow_now = read_dataset<std::int64_t>(f, "lattice_outflow_grading", {nz, nb}, path);
            rf.inflow_now = read_dataset<std::int64_t>(f, "lattice_inflow_grading", {nz, nb}, path);
        }
        rf.snapshot_time = read_dataset<double>(f, "snapshot_time", {-1}, path);
        const long long ns = static_cast<long long>(rf.snapshot_time.size());
        rf.snapshot_step = read_dataset<std::int64_t>(f, "snapshot_step", {ns}, path);
    }
    if (!has_link(f, "snapshots")) throw FileError(path + ": dataset /snapshots is missing");
    const RunFile& content = written ? *written : rf;

    // /lattice, block by block, with its row means and grading (to compare with the
    // last record below).
    const std::size_t nb = content.series.bins();
    std::vector<double> mean(static_cast<std::size_t>(rows));
    std::vector<std::int64_t> grad(static_cast<std::size_t>(rows) * nb);
    {
        Handle again = opened(H5Freopen(f), H5Fclose, path);
        const LatticeReader lat(std::move(again), path, "lattice", -1, shape);
        if (lattice) rf.lattice.resize(rows, nx);
        lat.for_each_block([&](Index first, Index count, const double* rows) {
            if (lattice) std::copy(rows, rows + count * nx, rf.lattice.data() + first * nx);
            row_means(rows, count, nx, mean.data() + first);
            grading_rows(rows, count, nx, content.series.edges, grad.data() + first * static_cast<Index>(nb));
        });
    }
    check_consistency(content, mean, grad, path);
    return rf;
}

}  // namespace detail

// Reads and checks a file written by write_run_file; every problem is a FileError
// naming the file.
// With lattice = false, /lattice is read and checked block by block but not kept (a
// split run restores it block by block: run_lattice()).
inline RunFile read_run_file(const std::string& path, bool lattice = true) {
    return detail::read_or_check_run_file(path, lattice, nullptr);
}

// Reads back a file just written from `written` and checks it holds exactly that,
// and passes every check a reader makes (checksums, the consistency of its lattice
// with its last record), in memory of the order of one chunk.
inline void check_written_run_file(const std::string& path, const RunFile& written) {
    detail::read_or_check_run_file(path, false, &written);
}

// The latest readable checkpoint of run directory `dir`: checkpoint.h5 or, whatever is
// wrong with that one, checkpoint_prev.h5, with the warning to give
// (checkpoint_fallback_warning). Nothing if the directory holds neither; a FileError
// (the latest's) if neither can be read.
struct LatestCheckpoint {
    RunFile file;
    std::string path;
    std::optional<std::string> warning;  // set when the previous one stands in for the latest
};
inline std::optional<LatestCheckpoint> read_latest_checkpoint(const std::string& dir, bool lattice = true) {
    std::optional<std::string> first_error;
    for (const std::string& p : {dir + "/checkpoint.h5", dir + "/checkpoint_prev.h5"}) {
        struct stat st;
        if (::lstat(p.c_str(), &st) != 0) continue;
        try {
            RunFile rf = read_run_file(p, lattice);
            if (rf.status != "checkpoint") throw FileError(p + ": not a checkpoint (status " + rf.status + ")");
            std::optional<std::string> warning;
            if (first_error) warning = checkpoint_fallback_warning(*first_error, p);
            return LatestCheckpoint{std::move(rf), p, warning};
        } catch (const FileError& e) {
            if (!first_error) first_error = e.what();
        }
    }
    if (first_error) throw FileError(*first_error);
    return std::nullopt;
}

// The lattice of a run file, or snapshot k (0-based) of a finished file, to read by blocks.
inline LatticeReader run_lattice(const std::string& path, const LatticeShape& shape) {
    return LatticeReader(open_run_file(path), path, "lattice", -1, shape);
}
inline LatticeReader run_lattice(const std::string& path, Index nz, Index nx) { return run_lattice(path, LatticeShape{0, nz, nx}); }
inline LatticeReader finished_snapshot(const std::string& path, std::size_t k, const LatticeShape& shape) {
    return LatticeReader(h5::open_for_reading(path), path, "snapshots", static_cast<long long>(k), shape);
}
inline LatticeReader finished_snapshot(const std::string& path, std::size_t k, Index nz, Index nx) {
    return finished_snapshot(path, k, LatticeShape{0, nz, nx});
}
// Reads snapshot k (0-based) of a finished file into out (nz x nx).
inline void read_snapshot(const std::string& path, std::size_t k, Lattice& out) {  // a closed column's
    finished_snapshot(path, k, out.rows(), out.cols()).read_all(out);
}

// The scene a snapshot file carries to tie it to its run: the run's scene without
// its list of snapshot times, which would make every snapshot file (and the work of
// checking it) grow with the number of snapshots.
inline Scene snapshot_scene(Scene sc) {
    sc.output.snapshots.clear();
    return sc;
}

// One snapshot on its own (a run keeps them beside its checkpoints until it ends):
// the same layout as a run file's /lattice, with the run's snapshot_scene text to tie
// it to its run.
inline void write_snapshot_file(const std::string& path, const std::string& scene_text, std::int64_t step,
                                double time, const LatticeShape& shape, const RowsOut& rows) {
    using namespace h5;
    quiet();
    WriteFile f(path);
    attr_string(f, "format", snapshot_format_name);
    attr_scalar<std::int64_t>(f, "format_version", format_version);
    attr_string(f, "scene", scene_text);
    attr_scalar<std::uint32_t>(f, "scene_crc32", crc32(scene_text));
    attr_scalar<std::int64_t>(f, "step", step);
    attr_scalar<double>(f, "time", time);
    const hsize_t z = static_cast<hsize_t>(shape.nz), x = static_cast<hsize_t>(shape.nx);
    std::vector<hsize_t> dims{z, x};
    if (shape.stations > 0) dims.insert(dims.begin(), static_cast<hsize_t>(shape.stations));
    Handle d = write_dataset<double>(f, "lattice", dims, nullptr, Layout{detail::lattice_chunk(z, x, shape.stations > 0), true, true, false});
    write_lattice(d, {}, shape, rows, "lattice");
    attr_scalar<std::uint32_t>(f, "strings_crc32", strings_crc32(f, path));  // the last attribute written
    f.commit();
}
inline void write_snapshot_file(const std::string& path, const std::string& scene_text, std::int64_t step,
                                double time, Index nz, Index nx, const RowsOut& rows) {
    write_snapshot_file(path, scene_text, step, time, LatticeShape{0, nz, nx}, rows);
}

// A snapshot file of the run whose snapshot_scene is `sc`, at `step`, checked, to read
// by blocks. (Files of grainca 0.2.0 carry the whole scene: its snapshot times are
// left out of the comparison too.)
inline LatticeReader open_snapshot_file(const std::string& path, const Scene& sc, std::int64_t step) {
    using namespace h5;
    Handle f = open_for_reading(path);
    if (read_attr_string(f, "format", path) != snapshot_format_name) throw FileError(path + ": not a grainca snapshot");
    check_strings_crc32(f, path);
    Scene other;
    try {
        other = snapshot_scene(parse_stored_scene_text(read_attr_string(f, "scene", path), path));
    } catch (const SceneError& e) {
        throw FileError(path + ": its scene is not valid: " + e.what());
    }
    const std::string diff = scene_difference(sc, other);
    if (!diff.empty()) throw FileError(path + " is from another scene (" + diff + " differs)");
    if (read_attr_scalar<std::int64_t>(f, "step", path) != step)
        throw FileError(path + ": holds another step than its run expects");
    return LatticeReader(std::move(f), path, "lattice", -1, lattice_shape(sc));
}

// Reads and checks the data of every snapshot a file read with read_run_file lists: a
// finished file's slabs of /snapshots, or a checkpoint's snapshot files beside it.
inline void check_snapshots(const std::string& path, const RunFile& rf) {
    const LatticeShape shape = lattice_shape(rf.scene);
    if (rf.status == "complete") {
        const h5::Handle f = h5::open_for_reading(path);  // once: each slab reads through a reopen of it
        for (std::size_t k = 0; k < rf.snapshot_time.size(); ++k)
            LatticeReader(h5::opened(H5Freopen(f), H5Fclose, path), path, "snapshots", static_cast<long long>(k), shape)
                .check_all();
        return;
    }
    const Scene sc = snapshot_scene(rf.scene);
    const std::string slash = path.find('/') == std::string::npos ? "" : path.substr(0, path.find_last_of('/') + 1);
    for (std::size_t k = 0; k < rf.snapshot_time.size(); ++k)
        open_snapshot_file(slash + snapshot_file_name(k), sc, rf.snapshot_step[k]).check_all();
}

}  // namespace grainca::io
