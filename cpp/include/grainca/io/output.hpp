// The output file (docs/output.md): one HDF5 layout for a finished run and for a
// checkpoint. Both hold the scene, the lattice with the engine's Progress, and the
// time series so far; a finished file adds the snapshots. Every dimension is a
// netCDF dimension scale, so xarray (engine="h5netcdf") opens it with coordinates.
#pragma once

#include "../scene.hpp"
#include "../simulation.hpp"
#include "../version.hpp"
#include "hdf5.hpp"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <set>
#include <fcntl.h>
#include <string>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

namespace grainca::io {

constexpr const char* format_name = "grainca";
constexpr std::int64_t format_version = 1;

// Log-spaced grading bins: `bins_per_decade` upper edges per decade over `decades`
// decades below the top edge, a power of ten at or above the largest initial size
// (sizes never grow). Bin 0 is (0, edge_0], bin k is (edge_{k-1}, edge_k].
constexpr int bins_per_decade = 8;
constexpr int decades = 12;

inline std::vector<double> grading_edges(double max_size) {
    const double top = std::ceil(std::log10(max_size));
    std::vector<double> e(bins_per_decade * decades + 1);
    for (std::size_t k = 0; k < e.size(); ++k)
        e[k] = std::pow(10.0, top - decades + static_cast<double>(k) / bins_per_decade);
    e.back() = std::max(e.back(), max_size);
    return e;
}

// Cells of each row per bin: out[i * nbins + k]. The bin of s is the first upper
// edge >= s (numpy: searchsorted(edges, s, side="left")); sizes above the top
// edge cannot occur and would be counted in the last bin.
// Rows in parallel: each row's counts are its own, so the thread count changes no bit.
inline void grading_rows(const double* s, Index nz, Index nx, const std::vector<double>& edges, std::int64_t* out,
                         int threads = 1) {
    const std::size_t nb = edges.size();
    threads = static_cast<double>(nz) * static_cast<double>(nx) >= parallel_min_cells ? threads : 1;
#pragma omp parallel for schedule(static) num_threads(threads)
    for (Index i = 0; i < nz; ++i) {
        std::int64_t* h = out + static_cast<std::size_t>(i) * nb;
        std::fill(h, h + nb, 0);
        const double* row = s + i * nx;
        for (Index j = 0; j < nx; ++j) {
            std::size_t k = static_cast<std::size_t>(std::lower_bound(edges.begin(), edges.end(), row[j]) - edges.begin());
            ++h[std::min(k, nb - 1)];
        }
    }
}
inline void grading(const Lattice& s, const std::vector<double>& edges, std::int64_t* out, int threads = 1) {
    grading_rows(s.data(), s.rows(), s.cols(), edges, out, threads);
}
// The grading of every row of a simulation (mpi::Distributed has its own: ADL finds it).
inline void grading_of(const Simulation& sim, const std::vector<double>& edges, std::int64_t* out) {
    grading(sim.lattice(), edges, out, sim.threads());
}

// The time series: one record per entry, appended in time order.
struct Series {
    std::vector<double> time;
    std::vector<std::int64_t> step, cycle;
    std::vector<std::uint64_t> crushes, segregation_swaps, mixing_swaps;
    std::vector<double> mean_size;       // records x nz
    std::vector<std::int64_t> grading;   // records x nz x bins
    std::vector<double> edges;           // bins (upper edges)

    std::size_t size() const { return time.size(); }
    std::size_t bins() const { return edges.size(); }

    // A record of the simulation's state, at schedule step `at` (>= its steps()
    // when the state is absorbing and no longer changes).
    template <class Sim>
    void record(const Sim& sim, std::int64_t at) {
        const Index nz = sim.scene().lattice.nz;
        time.push_back(static_cast<double>(at) * sim.scene().time.dt);
        step.push_back(at);
        cycle.push_back(sim.cycles_done());
        crushes.push_back(sim.counters().crushes);
        segregation_swaps.push_back(sim.counters().segregation_swaps);
        mixing_swaps.push_back(sim.counters().mixing_swaps);
        const std::vector<double> m = sim.row_mean();
        mean_size.insert(mean_size.end(), m.begin(), m.end());
        const std::size_t off = grading.size();
        grading.resize(off + static_cast<std::size_t>(nz) * bins());
        grading_of(sim, edges, grading.data() + off);
    }
};

// Everything a file holds apart from the snapshots' data.
struct RunFile {
    std::string scene_text;  // canonical TOML
    Scene scene;
    std::string status;      // "complete" or "checkpoint"
    std::string version;     // grainca version that wrote it
    Lattice lattice;
    Progress progress;
    std::int64_t record_every = 0;  // steps between records; 0: one record per cycle
    Series series;
    std::vector<double> snapshot_time;
    std::vector<std::int64_t> snapshot_step;
};

// The scene without its time.end: what must agree between a run and its checkpoints
// (resume --end changes the end, nothing else).
inline std::string scene_key(Scene sc) {
    sc.time.end.reset();
    return to_toml_text(sc);
}

// The first key at which two scenes differ, ignoring time.end ("" if none).
inline std::string scene_difference(const Scene& a, const Scene& b) {
    Scene x = a, y = b;
    x.time.end.reset();
    y.time.end.reset();
    const TomlValue ta = to_toml(x), tb = to_toml(y);
    std::string found;
    std::function<void(const TomlValue&, const TomlValue&, const std::string&)> walk =
        [&](const TomlValue& u, const TomlValue& v, const std::string& key) {
            if (!found.empty()) return;
            if (u.is_table() && v.is_table()) {
                std::set<std::string> keys;
                for (const auto& kv : u.as_table()) keys.insert(kv.first);
                for (const auto& kv : v.as_table()) keys.insert(kv.first);
                for (const auto& k : keys) {
                    const std::string sub = key.empty() ? k : key + "." + k;
                    auto iu = u.as_table().find(k), iv = v.as_table().find(k);
                    if (iu == u.as_table().end() || iv == v.as_table().end()) {
                        found = sub;
                        return;
                    }
                    walk(iu->second, iv->second, sub);
                }
                return;
            }
            std::ostringstream su, sv;
            su << std::setprecision(17) << u;
            sv << std::setprecision(17) << v;
            if (su.str() != sv.str()) found = key;
        };
    walk(ta, tb, "");
    return found;
}

namespace detail {

inline std::vector<hsize_t> lattice_chunk(hsize_t nz, hsize_t nx, bool leading) {
    const hsize_t target = 1 << 17;  // doubles per chunk: 1 MiB
    const hsize_t cx = std::min<hsize_t>(nx, target);
    const hsize_t cz = std::max<hsize_t>(1, std::min<hsize_t>(nz, target / cx));
    if (leading) return {1, cz, cx};
    return {cz, cx};
}

template <class T>
h5::Handle series_var(hid_t f, const std::string& name, const std::vector<T>& v, hid_t time_scale,
                      const std::string& units, const std::string& long_name) {
    h5::Handle d = h5::write_dataset(f, name, {static_cast<hsize_t>(v.size())}, v.data());
    h5::attach(d, time_scale, 0, name);
    if (!units.empty()) h5::attr_string(d, "units", units);
    h5::attr_string(d, "long_name", long_name);
    return d;
}

}  // namespace detail

// Where the snapshots' data come from when a file is written: the caller reads
// snapshot k into `out` (nz x nx).
using SnapshotSource = std::function<void(std::size_t k, Lattice& out)>;

// Writes `rf` (all but its lattice member) with `lattice` to `path`, created or
// truncated. A checkpoint lists the snapshots taken so far but leaves their data in
// the run directory: its /snapshots is unwritten and reads as NaN (the fill value).
// The caller makes the file durable and puts it in place (durable.hpp).
inline void write_run_file(const std::string& path, const RunFile& rf, const Lattice& lattice,
                           const SnapshotSource& snapshots = {}) {
    using namespace h5;
    quiet();
    const Scene& sc = rf.scene;
    const hsize_t nz = static_cast<hsize_t>(sc.lattice.nz), nx = static_cast<hsize_t>(sc.lattice.nx);
    const Series& se = rf.series;
    const hsize_t nt = se.size(), nb = se.bins(), ns = rf.snapshot_time.size();

    Handle f(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose, "cannot create " + path);
    attr_string(f, "format", format_name);
    attr_scalar<std::int64_t>(f, "format_version", format_version);
    attr_string(f, "grainca_version", version());
    attr_string(f, "status", rf.status);
    attr_string(f, "scene", rf.scene_text);
    attr_scalar<std::int64_t>(f, "seed", static_cast<std::int64_t>(sc.lattice.seed));
    attr_scalar<double>(f, "dt", sc.time.dt);
    attr_scalar<std::int64_t>(f, "steps", rf.progress.steps);
    attr_scalar<double>(f, "lattice_time", static_cast<double>(rf.progress.steps) * sc.time.dt);
    attr_scalar<std::int64_t>(f, "cycles_done", rf.progress.cycles_done);
    attr_scalar<std::uint64_t>(f, "crushes", rf.progress.counters.crushes);
    attr_scalar<std::uint64_t>(f, "segregation_swaps", rf.progress.counters.segregation_swaps);
    attr_scalar<std::uint64_t>(f, "mixing_swaps", rf.progress.counters.mixing_swaps);
    attr_scalar<std::int64_t>(f, "record_every_steps", rf.record_every);
    attr_string(f, "title", sc.description.empty() ? "grainca run" : sc.description);
    attr_string(f, "source", std::string("grainca ") + version());

    // Coordinates.
    std::vector<double> z(nz);
    for (hsize_t i = 0; i < nz; ++i) z[i] = row_centre(static_cast<Index>(i), sc.lattice.nz);
    Handle dz = write_dataset(f, "z", {nz}, z.data());
    make_scale(dz, "z");
    attr_string(dz, "long_name", "height of the row centre, (i + 1/2) / nz");
    attr_string(dz, "units", "H");
    std::vector<std::int64_t> x(nx);
    for (hsize_t j = 0; j < nx; ++j) x[j] = static_cast<std::int64_t>(j);
    Handle dx = write_dataset(f, "x", {nx}, x.data());
    make_scale(dx, "x");
    attr_string(dx, "long_name", "column index j (internal coordinate, periodic)");
    Handle dt = write_dataset(f, "time", {nt}, se.time.data(), Layout{{std::max<hsize_t>(nt, 1)}, false, false, true});
    make_scale(dt, "time");
    attr_string(dt, "long_name", "model time of the record, step * dt");
    Handle dsz = write_dataset(f, "size", {nb}, se.edges.data());
    make_scale(dsz, "size");
    attr_string(dsz, "long_name", "upper edge of the grading bin; bin k holds sizes in (size[k-1], size[k]], bin 0 (0, size[0]]");

    // Time series.
    detail::series_var(f, "step", se.step, dt, "", "engine step of the record");
    detail::series_var(f, "cycle", se.cycle, dt, "", "cycles of crushing completed");
    detail::series_var(f, "crushes", se.crushes, dt, "", "breakage events so far");
    detail::series_var(f, "segregation_swaps", se.segregation_swaps, dt, "", "segregation swaps so far");
    detail::series_var(f, "mixing_swaps", se.mixing_swaps, dt, "", "mixing swaps so far");
    {
        Handle d = write_dataset(f, "mean_size", {nt, nz}, se.mean_size.data());
        attach(d, dt, 0, "mean_size");
        attach(d, dz, 1, "mean_size");
        attr_string(d, "long_name", "row mean grainsize sbar_i(t)");
    }
    {
        Handle d = write_dataset(f, "grading", {nt, nz, nb}, se.grading.data(),
                                 Layout{{1, std::max<hsize_t>(1, std::min<hsize_t>(nz, (1 << 17) / nb)), nb}, true, false, true});
        attach(d, dt, 0, "grading");
        attach(d, dz, 1, "grading");
        attach(d, dsz, 2, "grading");
        attr_string(d, "long_name", "cells of the row in each size bin; F_i(size[k]) = cumsum(grading)[k] / nx");
    }

    // The lattice the file ends on: the final state, or the checkpoint's.
    {
        Handle d = write_dataset(f, "lattice", {nz, nx}, lattice.data(),
                                 Layout{detail::lattice_chunk(nz, nx, false), true, true, false});
        attach(d, dz, 0, "lattice");
        attach(d, dx, 1, "lattice");
        attr_string(d, "long_name", "grainsize s[i, j] at lattice_time");
        attr_scalar<double>(d, "time", static_cast<double>(rf.progress.steps) * sc.time.dt);
    }

    // Snapshots.
    Handle dst = write_dataset(f, "snapshot_time", {ns}, rf.snapshot_time.data(),
                               Layout{{std::max<hsize_t>(ns, 1)}, false, false, true});
    make_scale(dst, "snapshot_time");
    attr_string(dst, "long_name", "model time of the snapshot");
    {
        Handle d = write_dataset(f, "snapshot_step", {ns}, rf.snapshot_step.data(),
                                 Layout{{std::max<hsize_t>(ns, 1)}, false, false, true});
        attach(d, dst, 0, "snapshot_step");
        attr_string(d, "long_name", "engine step of the snapshot");
    }
    {
        std::vector<hsize_t> dims{ns, nz, nx};
        Handle d = write_dataset<double>(f, "snapshots", dims, nullptr,
                                         Layout{detail::lattice_chunk(nz, nx, true), true, true, true, true});
        attach(d, dst, 0, "snapshots");
        attach(d, dz, 1, "snapshots");
        attach(d, dx, 2, "snapshots");
        attr_string(d, "long_name", "grainsize s[i, j] at snapshot_time");
        if (ns > 0 && snapshots) {
            Lattice buf(sc.lattice.nz, sc.lattice.nx);
            for (hsize_t k = 0; k < ns; ++k) {
                snapshots(k, buf);
                write_slab(d, k, dims, buf.data(), "snapshots");
            }
        }
    }
    f.close("cannot write " + path);
}

// Opens a grainca output file for reading, after the checks every reader makes (a
// regular, non-empty HDF5 file of this format and version); every problem is a
// FileError naming the file.
inline h5::Handle open_run_file(const std::string& path) {
    using namespace h5;
    quiet();
    struct stat st;
    if (::stat(path.c_str(), &st) != 0) throw FileError(path + ": no such file");
    if (!S_ISREG(st.st_mode)) throw FileError(path + ": not a regular file");
    if (st.st_size == 0) throw FileError(path + ": empty file, not a grainca output file");
#if H5_VERSION_GE(1, 12, 0)
    const htri_t is = H5Fis_accessible(path.c_str(), H5P_DEFAULT);
#else
    const htri_t is = H5Fis_hdf5(path.c_str());
#endif
    if (is <= 0) {
        H5Eclear2(H5E_DEFAULT);
        throw FileError(path + ": not an HDF5 file");
    }
    const hid_t fid = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (fid < 0) throw FileError(path + ": cannot open the HDF5 file, truncated or corrupt (" + last_error() + ")");
    Handle f(fid, H5Fclose, path);
    if (!has_attr(f, "format") || read_attr_string(f, "format", path) != format_name)
        throw FileError(path + ": an HDF5 file, but not one written by grainca");
    const auto fv = read_attr_scalar<std::int64_t>(f, "format_version", path);
    if (fv != format_version)
        throw FileError(path + ": format_version " + std::to_string(fv) + " is not one this grainca (" + version() +
                        ") reads (it reads " + std::to_string(format_version) + ")");
    return f;
}

// Reads and checks a file written by write_run_file; every problem is a FileError
// naming the file.
inline RunFile read_run_file(const std::string& path) {
    using namespace h5;
    Handle f = open_run_file(path);
    RunFile rf;
    rf.version = read_attr_string(f, "grainca_version", path);
    rf.status = read_attr_string(f, "status", path);
    if (rf.status != "complete" && rf.status != "checkpoint")
        throw FileError(path + ": unknown status \"" + rf.status + "\"");
    rf.scene_text = read_attr_string(f, "scene", path);
    try {
        rf.scene = parse_scene_text(rf.scene_text, path + " (attribute scene)");
    } catch (const SceneError& e) {
        throw FileError(path + ": its scene is not valid: " + e.what());
    }
    if (to_toml_text(rf.scene) != rf.scene_text) throw FileError(path + ": its scene is not in canonical form");
    const Scene& sc = rf.scene;
    if (read_attr_scalar<std::int64_t>(f, "seed", path) != static_cast<std::int64_t>(sc.lattice.seed))
        throw FileError(path + ": attribute seed does not match the scene's lattice.seed");
    rf.progress.steps = read_attr_scalar<std::int64_t>(f, "steps", path);
    rf.progress.cycles_done = read_attr_scalar<std::int64_t>(f, "cycles_done", path);
    rf.progress.counters.crushes = read_attr_scalar<std::uint64_t>(f, "crushes", path);
    rf.progress.counters.segregation_swaps = read_attr_scalar<std::uint64_t>(f, "segregation_swaps", path);
    rf.progress.counters.mixing_swaps = read_attr_scalar<std::uint64_t>(f, "mixing_swaps", path);
    rf.record_every = read_attr_scalar<std::int64_t>(f, "record_every_steps", path);
    if (rf.progress.steps < 0 || rf.progress.cycles_done < 0 || rf.record_every < 0)
        throw FileError(path + ": negative step, cycle or record counts");

    const long long nz = sc.lattice.nz, nx = sc.lattice.nx;
    const auto lat = read_dataset<double>(f, "lattice", {nz, nx}, path);
    rf.lattice = Lattice(nz, nx);
    std::copy(lat.begin(), lat.end(), rf.lattice.data());
    for (double v : lat)
        if (!(v > 0) || !std::isfinite(v)) throw FileError(path + ": /lattice holds a grainsize that is not finite and > 0");

    Series& se = rf.series;
    se.time = read_dataset<double>(f, "time", {-1}, path);
    const long long nt = static_cast<long long>(se.time.size());
    if (nt < 1) throw FileError(path + ": the time series is empty");
    se.edges = read_dataset<double>(f, "size", {-1}, path);
    const long long nb = static_cast<long long>(se.edges.size());
    if (nb < 1 || !std::is_sorted(se.edges.begin(), se.edges.end()))
        throw FileError(path + ": /size must hold increasing bin edges");
    se.step = read_dataset<std::int64_t>(f, "step", {nt}, path);
    se.cycle = read_dataset<std::int64_t>(f, "cycle", {nt}, path);
    se.crushes = read_dataset<std::uint64_t>(f, "crushes", {nt}, path);
    se.segregation_swaps = read_dataset<std::uint64_t>(f, "segregation_swaps", {nt}, path);
    se.mixing_swaps = read_dataset<std::uint64_t>(f, "mixing_swaps", {nt}, path);
    se.mean_size = read_dataset<double>(f, "mean_size", {nt, nz}, path);
    se.grading = read_dataset<std::int64_t>(f, "grading", {nt, nz, nb}, path);
    for (long long k = 1; k < nt; ++k)
        if (se.step[k] < se.step[k - 1]) throw FileError(path + ": /step decreases");
    rf.snapshot_time = read_dataset<double>(f, "snapshot_time", {-1}, path);
    const long long ns = static_cast<long long>(rf.snapshot_time.size());
    rf.snapshot_step = read_dataset<std::int64_t>(f, "snapshot_step", {ns}, path);
    if (!has_link(f, "snapshots")) throw FileError(path + ": dataset /snapshots is missing");
    return rf;
}

// Reads snapshot k (0-based) of a finished file into out (nz x nx).
inline void read_snapshot(const std::string& path, std::size_t k, Lattice& out) {
    using namespace h5;
    quiet();
    Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, path);
    Handle d(H5Dopen2(f, "snapshots", H5P_DEFAULT), H5Dclose, path + ": /snapshots");
    Handle fs(H5Dget_space(d), H5Sclose, path);
    hsize_t dims[3] = {0, 0, 0};
    if (H5Sget_simple_extent_ndims(fs) != 3) throw FileError(path + ": /snapshots is not 3-D");
    H5Sget_simple_extent_dims(fs, dims, nullptr);
    if (k >= dims[0] || dims[1] != static_cast<hsize_t>(out.rows()) || dims[2] != static_cast<hsize_t>(out.cols()))
        throw FileError(path + ": /snapshots does not hold snapshot " + std::to_string(k) + " of this lattice");
    hsize_t start[3] = {k, 0, 0}, count[3] = {1, dims[1], dims[2]};
    check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, nullptr, count, nullptr), path);
    Handle ms(H5Screate_simple(3, count, nullptr), H5Sclose, path);
    if (H5Dread(d, H5T_NATIVE_DOUBLE, ms, fs, H5P_DEFAULT, out.data()) < 0)
        throw FileError(path + ": snapshot " + std::to_string(k) + " cannot be read (" + last_error() + ")");
}

// One snapshot on its own (a run keeps them beside its checkpoints until it ends):
// the same layout as a run file's /lattice, with the scene to tie it to its run.
inline void write_snapshot_file(const std::string& path, const std::string& scene_text, std::int64_t step,
                                double time, const Lattice& s) {
    using namespace h5;
    quiet();
    Handle f(H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT), H5Fclose, "cannot create " + path);
    attr_string(f, "format", "grainca-snapshot");
    attr_scalar<std::int64_t>(f, "format_version", format_version);
    attr_string(f, "scene", scene_text);
    attr_scalar<std::int64_t>(f, "step", step);
    attr_scalar<double>(f, "time", time);
    const hsize_t nz = static_cast<hsize_t>(s.rows()), nx = static_cast<hsize_t>(s.cols());
    write_dataset(f, "lattice", {nz, nx}, s.data(), Layout{detail::lattice_chunk(nz, nx, false), true, true, false});
    f.close("cannot write " + path);
}

inline void read_snapshot_file(const std::string& path, const Scene& sc, std::int64_t step, Lattice& out) {
    using namespace h5;
    quiet();
#if H5_VERSION_GE(1, 12, 0)
    if (H5Fis_accessible(path.c_str(), H5P_DEFAULT) <= 0) throw FileError(path + ": missing or not an HDF5 file");
#else
    if (H5Fis_hdf5(path.c_str()) <= 0) throw FileError(path + ": missing or not an HDF5 file");
#endif
    const hid_t fid = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
    if (fid < 0) throw FileError(path + ": cannot open the HDF5 file, truncated or corrupt (" + last_error() + ")");
    Handle f(fid, H5Fclose, path);
    if (read_attr_string(f, "format", path) != "grainca-snapshot") throw FileError(path + ": not a grainca snapshot");
    Scene other;
    try {
        other = parse_scene_text(read_attr_string(f, "scene", path), path);
    } catch (const SceneError& e) {
        throw FileError(path + ": its scene is not valid: " + e.what());
    }
    const std::string diff = scene_difference(sc, other);
    if (!diff.empty()) throw FileError(path + " is from another scene (" + diff + " differs)");
    if (read_attr_scalar<std::int64_t>(f, "step", path) != step)
        throw FileError(path + ": holds another step than its run expects");
    const auto v = read_dataset<double>(f, "lattice", {out.rows(), out.cols()}, path);
    std::copy(v.begin(), v.end(), out.data());
}

}  // namespace grainca::io
