// Block I/O of a lattice: written and read a block of rows at a time, each block
// checked as it is read (LatticeReader).
#pragma once

#include "../flow/channel.hpp"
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
// A channel's: its stations' rows one after the other (station c's row i is row
// c * nz + i), its largest grainsize, and its state restored from a file (the lattice
// of stations * nz rows, and the outflow and inflow tallies of the last record).
inline RowsOut rows_of(const Channel& ch) {
    return [&ch](Index first, Index count, double* out) {
        const Index nz = ch.scene().lattice.nz, nx = ch.scene().lattice.nx;
        while (count > 0) {
            const Index c = first / nz, i = first % nz, n = std::min(count, nz - i);
            const Lattice& s = ch.station(c).lattice();
            std::copy(s.data() + i * nx, s.data() + (i + n) * nx, out);
            first += n;
            count -= n;
            out += n * nx;
        }
    };
}
inline double max_size(const Channel& ch) {
    double m = 0;
    for (Index c = 0; c < ch.stations(); ++c) m = std::max(m, ch.station(c).lattice().maxCoeff());
    return m;
}
inline void restore_from(Channel& ch, const RunFile& rf, const std::string& path) {
    const Index nz = rf.scene.lattice.nz, nx = rf.scene.lattice.nx;
    if (rf.lattice.rows() != ch.stations() * nz || rf.lattice.cols() != nx)
        throw FileError(path + ": its lattice does not hold the channel's stations");
    std::vector<Lattice> st(static_cast<std::size_t>(ch.stations()));
    for (Index c = 0; c < ch.stations(); ++c) st[static_cast<std::size_t>(c)] = rf.lattice.middleRows(c * nz, nz);
    ch.restore(st, rf.progress);
    const std::vector<double>& e = rf.series.edges;
    ch.tally(e, Tally{e, rf.outflow_now}, Tally{e, rf.inflow_now});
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

// The shape of a state in a file: nz x nx cells, or, for a channel ([flow]), `stations`
// such columns, held in memory and passed block by block as stations * nz rows (station
// c's row i is row c * nz + i) and in a file with a station dimension before z.
struct LatticeShape {
    Index stations = 0;  // 0: a closed column, no station dimension
    Index nz = 0, nx = 0;
    Index rows() const { return std::max<Index>(1, stations) * nz; }
};
inline LatticeShape lattice_shape(const Scene& sc) { return {file_stations(sc), sc.lattice.nz, sc.lattice.nx}; }

// Fills a lattice dataset block by block, in order: a 2-D one (no `lead`), or the slab
// of a larger one whose leading indices are `lead`; a channel's stations one slab each.
inline void write_lattice(hid_t ds, const std::vector<hsize_t>& lead, const LatticeShape& shape, const RowsOut& rows,
                          const std::string& name) {
    const Index nz = shape.nz, nx = shape.nx;
    const Index block = row_block(nz, nx);
    std::vector<double> buf(static_cast<std::size_t>(std::min(block, nz) * nx));
    for (Index c = 0; c < std::max<Index>(1, shape.stations); ++c) {
        std::vector<hsize_t> at = lead;
        if (shape.stations > 0) at.push_back(static_cast<hsize_t>(c));
        for_each_row_block(nz, block, [&](Index first, Index count) {
            rows(c * nz + first, count, buf.data());
            h5::write_rows(ds, at, static_cast<hsize_t>(first), static_cast<hsize_t>(count), static_cast<hsize_t>(nx), buf.data(), name);
        });
    }
}
inline void write_lattice(hid_t ds, int rank, hsize_t lead, Index nz, Index nx, const RowsOut& rows, const std::string& name) {
    write_lattice(ds, rank == 3 ? std::vector<hsize_t>{lead} : std::vector<hsize_t>{}, LatticeShape{0, nz, nx}, rows, name);
}

// A lattice in a file, read a block of rows at a time: /lattice of a run or snapshot
// file, or slab k of a finished file's /snapshots; a channel's with its station
// dimension, read as stations * nz rows. Every block is checked as it is read (HDF5's
// checksums; sizes finite and > 0): a problem is a FileError naming the file.
class LatticeReader {
  public:
    LatticeReader(h5::Handle file, const std::string& path, const std::string& name, long long slab, Index nz, Index nx)
        : LatticeReader(std::move(file), path, name, slab, LatticeShape{0, nz, nx}) {}
    LatticeReader(h5::Handle file, const std::string& path, const std::string& name, long long slab, const LatticeShape& shape)
        : f_(std::move(file)), path_(path), name_(name), slab_(slab), shape_(shape) {
        using namespace h5;
        const std::string what = path + ": dataset /" + name;
        if (!has_link(f_, name)) throw FileError(what + " is missing");
        d_ = opened(H5Dopen2(f_, name.c_str(), H5P_DEFAULT), H5Dclose, what);
        Handle sp = opened(H5Dget_space(d_), H5Sclose, what);
        const int rank = H5Sget_simple_extent_ndims(sp);
        const int lead = (slab < 0 ? 0 : 1) + (shape.stations > 0 ? 1 : 0);
        if (rank != 2 + lead)
            throw FileError(what + " has " + std::to_string(rank) + " dimensions, expected " + std::to_string(2 + lead));
        hsize_t dims[4] = {0, 0, 0, 0};
        H5Sget_simple_extent_dims(sp, dims, nullptr);
        const hsize_t* d = dims + lead;
        if (slab >= 0 && static_cast<hsize_t>(slab) >= dims[0])
            throw FileError(what + " does not hold snapshot " + std::to_string(slab));
        if (shape.stations > 0 && dims[lead - 1] != static_cast<hsize_t>(shape.stations))
            throw FileError(what + " holds " + std::to_string(dims[lead - 1]) + " stations, which does not fit the scene (flow.stations = " +
                            std::to_string(shape.stations) + ")");
        if (d[0] != static_cast<hsize_t>(shape.nz) || d[1] != static_cast<hsize_t>(shape.nx))
            throw FileError(what + " is " + std::to_string(d[0]) + " x " + std::to_string(d[1]) +
                            ", which does not fit the scene (lattice.nz = " + std::to_string(shape.nz) +
                            ", lattice.nx = " + std::to_string(shape.nx) + ")");
        Handle ft = opened(H5Dget_type(d_), H5Tclose, what);
        if (H5Tget_class(ft) != H5T_FLOAT) throw FileError(what + " has the wrong element type");
        check_declared_size(d_, static_cast<hsize_t>(shape.rows()) * static_cast<hsize_t>(shape.nx), what);  // before a reader allocates it
    }

    // Rows [first, first + count) of the stations * nz (a block never spans two stations
    // when it comes from for_each_block; any other is read a station's part at a time).
    void read(Index first, Index count, double* out) const {
        const Index nz = shape_.nz, nx = shape_.nx;
        while (count > 0) {
            std::vector<hsize_t> lead;
            if (slab_ >= 0) lead.push_back(static_cast<hsize_t>(slab_));
            const Index c = first / nz, i = first % nz, n = std::min(count, nz - i);
            if (shape_.stations > 0) lead.push_back(static_cast<hsize_t>(c));
            if (!h5::read_rows(d_, lead, static_cast<hsize_t>(i), static_cast<hsize_t>(n), static_cast<hsize_t>(nx), out, name_))
                throw FileError(path_ + ": dataset /" + name_ + " cannot be read (" + h5::last_error() + ")");
            for (Index k = 0; k < n * nx; ++k)
                if (!(out[k] > 0) || !std::isfinite(out[k]))
                    throw FileError(path_ + ": /" + name_ + " holds a grainsize that is not finite and > 0");
            first += n;
            count -= n;
            out += n * nx;
        }
    }
    RowsOut rows() const {
        return [this](Index first, Index count, double* out) { read(first, count, out); };
    }
    void read_all(Lattice& out) const {
        out.resize(shape_.rows(), shape_.nx);
        read(0, shape_.rows(), out.data());
    }
    // Reads and checks every block without keeping it; f(first, count, rows) sees each.
    template <class F>
    void for_each_block(F&& f) const {
        const Index nz = shape_.nz, nx = shape_.nx;
        const Index block = row_block(nz, nx);
        std::vector<double> buf(static_cast<std::size_t>(std::min(block, nz) * nx));
        for (Index c = 0; c < std::max<Index>(1, shape_.stations); ++c)
            for_each_row_block(nz, block, [&](Index first, Index count) {
                read(c * nz + first, count, buf.data());
                f(c * nz + first, count, buf.data());
            });
    }
    void check_all() const {
        for_each_block([](Index, Index, const double*) {});
    }
    Index rows_per_block() const { return row_block(shape_.nz, shape_.nx); }

  private:
    h5::Handle f_, d_;
    std::string path_, name_;
    long long slab_;
    LatticeShape shape_;
};

// Where the snapshots' data come from when a file is written: a reader of snapshot k.
using SnapshotSource = std::function<LatticeReader(std::size_t k)>;

}  // namespace grainca::io
