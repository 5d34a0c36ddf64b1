// Block I/O of a lattice: written and read a block of rows at a time, each block
// checked as it is read (LatticeReader).
#pragma once

#include "../simulation.hpp"
#include "hdf5.hpp"
#include "series.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

namespace grainca::io {

namespace detail {

inline std::vector<hsize_t> lattice_chunk(hsize_t nz, hsize_t nx, bool leading) {
    const hsize_t target = 1 << 17;  // doubles per chunk: 1 MiB
    const hsize_t cx = std::min<hsize_t>(nx, target);
    const hsize_t cz = std::max<hsize_t>(1, std::min<hsize_t>(nz, target / cx));
    if (leading) return {1, cz, cx};
    return {cz, cx};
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
        d_ = opened(H5Dopen2(f_, name.c_str(), H5P_DEFAULT), H5Dclose, what);
        Handle sp = opened(H5Dget_space(d_), H5Sclose, what);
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
        Handle ft = opened(H5Dget_type(d_), H5Tclose, what);
        if (H5Tget_class(ft) != H5T_FLOAT) throw FileError(what + " has the wrong element type");
        check_declared_size(d_, static_cast<hsize_t>(nz) * static_cast<hsize_t>(nx), what);  // before a reader allocates it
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

}  // namespace grainca::io
