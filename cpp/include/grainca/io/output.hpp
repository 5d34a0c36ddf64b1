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
// The other files grainca writes, named so that a reader can say what it was given.
constexpr const char* snapshot_format_name = "grainca-snapshot";  // a run directory's snapshot
constexpr const char* sweep_format_name = "grainca-sweep";        // a sweep's index (sweep_index.hpp)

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
    std::vector<std::uint64_t> segregation_substeps;  // cumulative, as the counters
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
        segregation_substeps.push_back(sim.counters().segregation_substeps);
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

// The first key at which two scene tables differ ("" if none), compared as values
// (numbers as printed to 17 digits). A key in `may_lack` may be missing from `a`.
inline std::string toml_difference(const TomlValue& ta, const TomlValue& tb, const std::set<std::string>& may_lack = {}) {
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
                    if (iu == u.as_table().end() && iv != v.as_table().end() && may_lack.count(sub)) continue;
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

// The first key at which two scenes differ, ignoring time.end ("" if none).
inline std::string scene_difference(const Scene& a, const Scene& b) {
    Scene x = a, y = b;
    x.time.end.reset();
    y.time.end.reset();
    return toml_difference(to_toml(x), to_toml(y));
}

// Where a file's scene text departs from the canonical form of the scene it parses to
// ("" if nowhere). Compared as a structure, not as text, and a key added since the
// file's version (keys_added_since_0_1_0) may be absent: its default stands in.
inline std::string non_canonical_key(const std::string& text, const Scene& sc, const std::string& name) {
    return toml_difference(parse_toml_text(text, name), to_toml(sc), keys_added_since_0_1_0());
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

// CF attributes of a coordinate variable: its units ("1": the model's quantities are
// dimensionless, time in the model's time unit, heights in units of the layer depth H,
// sizes in the initial size scale) and the axis it is (X, Z, T; "" for none). Each
// coordinate has its long_name already; no standard name fits a model time or a
// grainsize, so none is given.
inline void cf_coordinate(hid_t d, const std::string& units, const std::string& axis) {
    h5::attr_string(d, "units", units);
    if (!axis.empty()) h5::attr_string(d, "axis", axis);
}

}  // namespace detail

// A lattice is written and read a block of rows at a time, so that a lattice split
// over processes is never whole in one of them (mpi/distributed.hpp gathers and
// scatters block by block). RowsOut fills `out` with rows [first, first + count).
using RowsOut = std::function<void(Index first, Index count, double* out)>;

inline RowsOut rows_of(const Lattice& s) {
    return [&s](Index first, Index count, double* out) {
        std::copy(s.data() + first * s.cols(), s.data() + (first + count) * s.cols(), out);
    };
}
// A simulation's rows and largest grainsize (mpi::Distributed has its own: ADL finds them).
inline RowsOut rows_of(const Simulation& sim) { return rows_of(sim.lattice()); }
inline double max_size(const Simulation& sim) { return sim.lattice().maxCoeff(); }
// Restores a simulation from a file read with read_run_file (its lattice kept).
inline void restore_from(Simulation& sim, const RunFile& rf, const std::string& /*path*/) {
    sim.restore(rf.lattice, rf.progress);
}

// The rows of a block: one chunk's, so that every write fills whole chunks.
inline Index row_block(Index nz, Index nx) {
    return static_cast<Index>(detail::lattice_chunk(static_cast<hsize_t>(nz), static_cast<hsize_t>(nx), false)[0]);
}

// f(first, count) for the blocks of `block` rows of an nz-row lattice, in order.
template <class F>
void for_each_row_block(Index nz, Index block, F&& f) {
    for (Index first = 0; first < nz; first += block) f(first, std::min(block, nz - first));
}

// Fills a lattice dataset (2-D, or slab `lead` of a 3-D one) block by block, in order.
inline void write_lattice(hid_t ds, int rank, hsize_t lead, Index nz, Index nx, const RowsOut& rows,
                          const std::string& name) {
    const Index block = row_block(nz, nx);
    std::vector<double> buf(static_cast<std::size_t>(std::min(block, nz) * nx));
    for_each_row_block(nz, block, [&](Index first, Index count) {
        rows(first, count, buf.data());
        h5::write_rows(ds, rank, lead, static_cast<hsize_t>(first), static_cast<hsize_t>(count),
                       static_cast<hsize_t>(nx), buf.data(), name);
    });
}

// A lattice in a file, read a block of rows at a time: /lattice of a run or snapshot
// file, or slab k of a finished file's /snapshots. Every block is checked as it is
// read (HDF5's checksums; sizes finite and > 0): a problem is a FileError naming the file.
class LatticeReader {
  public:
    LatticeReader(h5::Handle file, const std::string& path, const std::string& name, long long slab, Index nz, Index nx)
        : f_(std::move(file)), path_(path), name_(name), slab_(slab), nz_(nz), nx_(nx) {
        using namespace h5;
        const std::string what = path + ": dataset /" + name;
        if (!has_link(f_, name)) throw FileError(what + " is missing");
        d_ = Handle(H5Dopen2(f_, name.c_str(), H5P_DEFAULT), H5Dclose, what);
        Handle sp(H5Dget_space(d_), H5Sclose, what);
        rank_ = H5Sget_simple_extent_ndims(sp);
        const int want = slab < 0 ? 2 : 3;
        if (rank_ != want)
            throw FileError(what + " has " + std::to_string(rank_) + " dimensions, expected " + std::to_string(want));
        hsize_t dims[3] = {0, 0, 0};
        H5Sget_simple_extent_dims(sp, dims, nullptr);
        const hsize_t* d = slab < 0 ? dims : dims + 1;
        if (slab >= 0 && static_cast<hsize_t>(slab) >= dims[0])
            throw FileError(what + " does not hold snapshot " + std::to_string(slab));
        if (d[0] != static_cast<hsize_t>(nz) || d[1] != static_cast<hsize_t>(nx))
            throw FileError(what + " is " + std::to_string(d[0]) + " x " + std::to_string(d[1]) +
                            ", which does not fit the scene (lattice.nz = " + std::to_string(nz) +
                            ", lattice.nx = " + std::to_string(nx) + ")");
        Handle ft(H5Dget_type(d_), H5Tclose, what);
        if (H5Tget_class(ft) != H5T_FLOAT) throw FileError(what + " has the wrong element type");
    }

    void read(Index first, Index count, double* out) const {
        const hsize_t lead = slab_ < 0 ? 0 : static_cast<hsize_t>(slab_);
        if (!h5::read_rows(d_, rank_, lead, static_cast<hsize_t>(first), static_cast<hsize_t>(count),
                           static_cast<hsize_t>(nx_), out, name_))
            throw FileError(path_ + ": dataset /" + name_ + " cannot be read (" + h5::last_error() + ")");
        for (Index k = 0; k < count * nx_; ++k)
            if (!(out[k] > 0) || !std::isfinite(out[k]))
                throw FileError(path_ + ": /" + name_ + " holds a grainsize that is not finite and > 0");
    }
    RowsOut rows() const {
        return [this](Index first, Index count, double* out) { read(first, count, out); };
    }
    void read_all(Lattice& out) const {
        out.resize(nz_, nx_);
        read(0, nz_, out.data());
    }
    // Reads and checks every block without keeping it; f(first, count, rows) sees each.
    template <class F>
    void for_each_block(F&& f) const {
        const Index block = row_block(nz_, nx_);
        std::vector<double> buf(static_cast<std::size_t>(std::min(block, nz_) * nx_));
        for_each_row_block(nz_, block, [&](Index first, Index count) {
            read(first, count, buf.data());
            f(first, count, buf.data());
        });
    }
    void check_all() const {
        for_each_block([](Index, Index, const double*) {});
    }
    Index rows_per_block() const { return row_block(nz_, nx_); }

  private:
    h5::Handle f_, d_;
    std::string path_, name_;
    long long slab_;
    Index nz_, nx_;
    int rank_ = 0;
};

// Where the snapshots' data come from when a file is written: a reader of snapshot k.
using SnapshotSource = std::function<LatticeReader(std::size_t k)>;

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
    attr_scalar<std::uint64_t>(f, "crushes", rf.progress.counters.crushes);
    attr_scalar<std::uint64_t>(f, "segregation_swaps", rf.progress.counters.segregation_swaps);
    attr_scalar<std::uint64_t>(f, "mixing_swaps", rf.progress.counters.mixing_swaps);
    attr_scalar<std::uint64_t>(f, "segregation_substeps", rf.progress.counters.segregation_substeps);
    attr_scalar<std::int64_t>(f, "record_every_steps", rf.record_every);
    attr_string(f, "title", sc.description.empty() ? "grainca run" : sc.description);
    attr_string(f, "source", std::string("grainca ") + version());
    // CF conventions: netCDF tools label the axes from the coordinates' attributes
    // (cf_coordinate below). Attributes only: no dataset's data depend on them.
    attr_string(f, "Conventions", "CF-1.8");

    // Coordinates.
    std::vector<double> z(nz);
    for (hsize_t i = 0; i < nz; ++i) z[i] = row_centre(static_cast<Index>(i), sc.lattice.nz);
    Handle dz = write_dataset(f, "z", {nz}, z.data());
    make_scale(dz, "z");
    attr_string(dz, "long_name", "height of the row centre over the layer depth H, (i + 1/2) / nz");
    detail::cf_coordinate(dz, "1", "Z");
    attr_string(dz, "positive", "up");
    std::vector<std::int64_t> x(nx);
    for (hsize_t j = 0; j < nx; ++j) x[j] = static_cast<std::int64_t>(j);
    Handle dx = write_dataset(f, "x", {nx}, x.data());
    make_scale(dx, "x");
    attr_string(dx, "long_name", "column index j (internal coordinate, periodic)");
    detail::cf_coordinate(dx, "1", "X");
    Handle dt = write_dataset(f, "time", {nt}, se.time.data(), Layout{{std::max<hsize_t>(nt, 1)}, false, false, true});
    make_scale(dt, "time");
    attr_string(dt, "long_name", "model time of the record, step * dt");
    detail::cf_coordinate(dt, "1", "T");
    Handle dsz = write_dataset(f, "size", {nb}, se.edges.data());
    make_scale(dsz, "size");
    attr_string(dsz, "long_name", "upper edge of the grading bin; bin k holds sizes in (size[k-1], size[k]], bin 0 (0, size[0]]");
    detail::cf_coordinate(dsz, "1", "");

    // Time series.
    detail::series_var(f, "step", se.step, dt, "", "engine step of the record");
    detail::series_var(f, "cycle", se.cycle, dt, "", "cycles of crushing completed");
    detail::series_var(f, "crushes", se.crushes, dt, "", "breakage events so far");
    detail::series_var(f, "segregation_swaps", se.segregation_swaps, dt, "", "segregation swaps so far");
    detail::series_var(f, "mixing_swaps", se.mixing_swaps, dt, "", "mixing swaps so far");
    detail::series_var(f, "segregation_substeps", se.segregation_substeps, dt, "",
                       "segregation sub-steps so far (the steps with segregation on, more where a step was split)");
    {
        Handle d = write_dataset(f, "mean_size", {nt, nz}, se.mean_size.data());
        attach(d, dt, 0, "mean_size");
        attach(d, dz, 1, "mean_size");
        attr_string(d, "long_name", "row mean grainsize sbar_i(t)");
        attr_string(d, "units", "1");
    }
    {
        Handle d = write_dataset(f, "grading", {nt, nz, nb}, se.grading.data(),
                                 Layout{{1, std::max<hsize_t>(1, std::min<hsize_t>(nz, (1 << 17) / nb)), nb}, true, false, true});
        attach(d, dt, 0, "grading");
        attach(d, dz, 1, "grading");
        attach(d, dsz, 2, "grading");
        attr_string(d, "long_name", "cells of the row in each size bin; F_i(size[k]) = cumsum(grading)[k] / nx");
        attr_string(d, "units", "1");
    }

    // The lattice the file ends on: the final state, or the checkpoint's.
    {
        Handle d = write_dataset<double>(f, "lattice", {nz, nx}, nullptr,
                                         Layout{detail::lattice_chunk(nz, nx, false), true, true, false});
        write_lattice(d, 2, 0, sc.lattice.nz, sc.lattice.nx, lattice, "lattice");
        attach(d, dz, 0, "lattice");
        attach(d, dx, 1, "lattice");
        attr_string(d, "long_name", "grainsize s[i, j] at lattice_time");
        attr_string(d, "units", "1");
        attr_scalar<double>(d, "time", static_cast<double>(rf.progress.steps) * sc.time.dt);
    }

    // Snapshots.
    Handle dst = write_dataset(f, "snapshot_time", {ns}, rf.snapshot_time.data(),
                               Layout{{std::max<hsize_t>(ns, 1)}, false, false, true});
    make_scale(dst, "snapshot_time");
    attr_string(dst, "long_name", "model time of the snapshot");
    detail::cf_coordinate(dst, "1", "T");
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
        attr_string(d, "units", "1");
        if (ns > 0 && snapshots)
            for (hsize_t k = 0; k < ns; ++k) {
                const LatticeReader snap = snapshots(k);
                write_lattice(d, 3, k, sc.lattice.nz, sc.lattice.nx, snap.rows(), "snapshots");
            }
    }
    attr_scalar<std::uint32_t>(f, "strings_crc32", strings_crc32(f, path));  // the last attribute written
    f.commit();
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

// The attributes against the data, and the series against itself: what a damaged
// or edited file cannot keep true. `mean` and `grad` are the row means and grading
// of /lattice. Every record's grading counts nx cells per row; a record's time is
// its step * dt; counters never decrease; the lattice's progress (steps, counters)
// is the last record's when that record is at or after it (a state that no longer
// changes), else it lies between the last record and the next one due.
inline void check_consistency(const RunFile& rf, const std::vector<double>& mean, const std::vector<std::int64_t>& grad,
                              const std::string& path) {
    const Series& se = rf.series;
    const Scene& sc = rf.scene;
    const std::size_t nt = se.size(), nz = static_cast<std::size_t>(sc.lattice.nz), nb = se.bins();
    auto bad = [&](const std::string& what) { throw FileError(path + ": " + what + " (the file is damaged or was edited)"); };
    for (std::size_t k = 0; k < nt; ++k) {
        if (se.time[k] != static_cast<double>(se.step[k]) * sc.time.dt) bad("/time is not /step * dt at record " + std::to_string(k));
        if (k > 0 && (se.cycle[k] < se.cycle[k - 1] || se.crushes[k] < se.crushes[k - 1] ||
                      se.segregation_swaps[k] < se.segregation_swaps[k - 1] || se.mixing_swaps[k] < se.mixing_swaps[k - 1] ||
                      se.segregation_substeps[k] < se.segregation_substeps[k - 1]))
            bad("a counter of the series decreases at record " + std::to_string(k));
        for (std::size_t i = 0; i < nz; ++i) {
            std::int64_t cells = 0;
            for (std::size_t b = 0; b < nb; ++b) cells += se.grading[(k * nz + i) * nb + b];
            if (cells != sc.lattice.nx) bad("/grading of record " + std::to_string(k) + " does not count lattice.nx cells in row " + std::to_string(i));
        }
    }
    for (std::size_t k = 0; k < rf.snapshot_time.size(); ++k)
        if (rf.snapshot_time[k] != static_cast<double>(rf.snapshot_step[k]) * sc.time.dt ||
            (k > 0 && rf.snapshot_step[k] < rf.snapshot_step[k - 1]))
            bad("/snapshot_time is not /snapshot_step * dt, or decreases, at snapshot " + std::to_string(k));
    const Progress& p = rf.progress;
    const std::size_t last = nt - 1;
    const Counters& c = p.counters;
    // A cycle that found nothing to break ends without a step, so a checkpoint taken
    // then is one cycle ahead of the last record at the same step.
    const bool cycle_ok = rf.status == "checkpoint"
                              ? se.cycle[last] <= p.cycles_done && p.cycles_done <= se.cycle[last] + 1
                              : se.cycle[last] == p.cycles_done || se.step[last] < p.steps;
    if (!cycle_ok) bad("attribute cycles_done does not match the last record of /cycle");
    if (se.step[last] >= p.steps) {
        if (se.crushes[last] != c.crushes ||
            se.segregation_swaps[last] != c.segregation_swaps || se.mixing_swaps[last] != c.mixing_swaps ||
            se.segregation_substeps[last] != c.segregation_substeps)
            bad("the attributes steps and the counters do not match the last record");
        if (!std::equal(mean.begin(), mean.end(), se.mean_size.begin() + static_cast<std::ptrdiff_t>(last * nz)))
            bad("/lattice does not have the row means of the last record of /mean_size");
        if (!std::equal(grad.begin(), grad.end(), se.grading.begin() + static_cast<std::ptrdiff_t>(last * nz * nb)))
            bad("/lattice does not have the grading of the last record of /grading");
    } else {
        if (rf.status != "checkpoint") bad("attribute steps is after the last record of a complete file");
        if (se.crushes[last] > c.crushes ||
            se.segregation_swaps[last] > c.segregation_swaps || se.mixing_swaps[last] > c.mixing_swaps ||
            se.segregation_substeps[last] > c.segregation_substeps)
            bad("the counter attributes are behind the last record");
        // (A checkpoint between steps may land on the next record's step before that
        // record is taken.)
        if (!sc.cycles && rf.record_every > 0 && p.steps > (se.step[last] / rf.record_every + 1) * rf.record_every)
            bad("attribute steps is past the record due after the last one");
    }
}

// Reads and checks a file written by write_run_file; every problem is a FileError
// naming the file.
// With lattice = false, /lattice is read and checked block by block but not kept (a
// split run restores it block by block: run_lattice()).
inline RunFile read_run_file(const std::string& path, bool lattice = true) {
    using namespace h5;
    Handle f = open_run_file(path);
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
    rf.progress.counters.crushes = read_attr_scalar<std::uint64_t>(f, "crushes", path);
    rf.progress.counters.segregation_swaps = read_attr_scalar<std::uint64_t>(f, "segregation_swaps", path);
    rf.progress.counters.mixing_swaps = read_attr_scalar<std::uint64_t>(f, "mixing_swaps", path);
    // Files of grainca 0.1.0 predate sub-steps: every step with segregation on was one.
    const bool old_file = !has_attr(f, "segregation_substeps");
    const auto unsplit = [&](std::int64_t steps) { return sc.segregation_on() ? static_cast<std::uint64_t>(steps) : 0; };
    rf.progress.counters.segregation_substeps =
        old_file ? unsplit(rf.progress.steps) : read_attr_scalar<std::uint64_t>(f, "segregation_substeps", path);
    rf.record_every = read_attr_scalar<std::int64_t>(f, "record_every_steps", path);
    if (rf.progress.steps < 0 || rf.progress.cycles_done < 0 || rf.record_every < 0)
        throw FileError(path + ": negative step, cycle or record counts");

    const long long nz = sc.lattice.nz, nx = sc.lattice.nx;
    if (read_attr_scalar<double>(f, "dt", path) != sc.time.dt)
        throw FileError(path + ": attribute dt does not match the scene's time.dt");
    if (read_attr_scalar<double>(f, "lattice_time", path) != static_cast<double>(rf.progress.steps) * sc.time.dt)
        throw FileError(path + ": attribute lattice_time is not steps * dt");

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
    if (old_file) {
        if (has_link(f, "segregation_substeps")) throw FileError(path + ": /segregation_substeps without its attribute");
        for (std::int64_t n : se.step) se.segregation_substeps.push_back(unsplit(n));
    } else {
        se.segregation_substeps = read_dataset<std::uint64_t>(f, "segregation_substeps", {nt}, path);
    }
    se.mean_size = read_dataset<double>(f, "mean_size", {nt, nz}, path);
    se.grading = read_dataset<std::int64_t>(f, "grading", {nt, nz, nb}, path);
    for (long long k = 1; k < nt; ++k)
        if (se.step[k] < se.step[k - 1]) throw FileError(path + ": /step decreases");
    rf.snapshot_time = read_dataset<double>(f, "snapshot_time", {-1}, path);
    const long long ns = static_cast<long long>(rf.snapshot_time.size());
    rf.snapshot_step = read_dataset<std::int64_t>(f, "snapshot_step", {ns}, path);
    if (!has_link(f, "snapshots")) throw FileError(path + ": dataset /snapshots is missing");

    // /lattice, block by block, with its row means and grading (to compare with the
    // last record below).
    std::vector<double> mean(static_cast<std::size_t>(nz));
    std::vector<std::int64_t> grad(static_cast<std::size_t>(nz * nb));
    {
        Handle again(H5Freopen(f), H5Fclose, path);
        const LatticeReader lat(std::move(again), path, "lattice", -1, nz, nx);
        if (lattice) rf.lattice.resize(nz, nx);
        lat.for_each_block([&](Index first, Index count, const double* rows) {
            if (lattice) std::copy(rows, rows + count * nx, rf.lattice.data() + first * nx);
            row_means(rows, count, nx, mean.data() + first);
            grading_rows(rows, count, nx, se.edges, grad.data() + first * nb);
        });
    }
    check_consistency(rf, mean, grad, path);
    return rf;
}

// The lattice of a run file, or snapshot k (0-based) of a finished file, to read by blocks.
inline LatticeReader run_lattice(const std::string& path, Index nz, Index nx) {
    return LatticeReader(open_run_file(path), path, "lattice", -1, nz, nx);
}
inline LatticeReader finished_snapshot(const std::string& path, std::size_t k, Index nz, Index nx) {
    h5::quiet();
    h5::Handle f(H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose, path);
    return LatticeReader(std::move(f), path, "snapshots", static_cast<long long>(k), nz, nx);
}
// Reads snapshot k (0-based) of a finished file into out (nz x nx).
inline void read_snapshot(const std::string& path, std::size_t k, Lattice& out) {
    finished_snapshot(path, k, out.rows(), out.cols()).read_all(out);
}

// One snapshot on its own (a run keeps them beside its checkpoints until it ends):
// the same layout as a run file's /lattice, with the scene to tie it to its run.
inline void write_snapshot_file(const std::string& path, const std::string& scene_text, std::int64_t step,
                                double time, Index nz, Index nx, const RowsOut& rows) {
    using namespace h5;
    quiet();
    WriteFile f(path);
    attr_string(f, "format", snapshot_format_name);
    attr_scalar<std::int64_t>(f, "format_version", format_version);
    attr_string(f, "scene", scene_text);
    attr_scalar<std::uint32_t>(f, "scene_crc32", crc32(scene_text));
    attr_scalar<std::int64_t>(f, "step", step);
    attr_scalar<double>(f, "time", time);
    const hsize_t z = static_cast<hsize_t>(nz), x = static_cast<hsize_t>(nx);
    Handle d = write_dataset<double>(f, "lattice", {z, x}, nullptr, Layout{detail::lattice_chunk(z, x, false), true, true, false});
    write_lattice(d, 2, 0, nz, nx, rows, "lattice");
    attr_scalar<std::uint32_t>(f, "strings_crc32", strings_crc32(f, path));  // the last attribute written
    f.commit();
}

// A snapshot file of the run of `sc` at `step`, checked, to read by blocks.
inline LatticeReader open_snapshot_file(const std::string& path, const Scene& sc, std::int64_t step) {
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
    if (read_attr_string(f, "format", path) != snapshot_format_name) throw FileError(path + ": not a grainca snapshot");
    check_strings_crc32(f, path);
    Scene other;
    try {
        other = parse_stored_scene_text(read_attr_string(f, "scene", path), path);
    } catch (const SceneError& e) {
        throw FileError(path + ": its scene is not valid: " + e.what());
    }
    const std::string diff = scene_difference(sc, other);
    if (!diff.empty()) throw FileError(path + " is from another scene (" + diff + " differs)");
    if (read_attr_scalar<std::int64_t>(f, "step", path) != step)
        throw FileError(path + ": holds another step than its run expects");
    return LatticeReader(std::move(f), path, "lattice", -1, sc.lattice.nz, sc.lattice.nx);
}

}  // namespace grainca::io
