// A thin, exception-safe layer over the HDF5 C API (Debian's serial libhdf5):
// owning handles, typed datasets and attributes, netCDF-style dimension scales,
// and errors reduced to one line. Only the executable and the io headers
// include HDF5; the engine knows nothing of it.
#pragma once

#include <hdf5.h>
#include <hdf5_hl.h>

#include "checked_driver.hpp"
#include "errors.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <exception>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace grainca::io {

// CRC-32 (IEEE 802.3, as zlib.crc32) of a text: the check of a string attribute,
// whose value HDF5 keeps in its global heap, which has no checksum of its own.
inline std::uint32_t crc32(const std::string& text) {
    std::uint32_t c = 0xFFFFFFFFu;
    for (unsigned char b : text) {
        c ^= b;
        for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return c ^ 0xFFFFFFFFu;
}

namespace h5 {

// The innermost message of HDF5's error stack, i.e. the cause ("truncated file: eof = ...").
inline std::string last_error() {
    std::string msg;
    auto walk = [](unsigned n, const H5E_error2_t* e, void* data) -> herr_t {
        auto* m = static_cast<std::string*>(data);
        if (n == 0 && e && e->desc) *m = e->desc;
        return 0;
    };
    H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, walk, &msg);
    H5Eclear2(H5E_DEFAULT);
    // A failed write's message holds a whole record (time, buffer, offsets...); its
    // system error ("No space left on device") is what the reader needs.
    const auto at = msg.find("error message = '");
    if (at != std::string::npos) {
        const auto from = at + 17, to = msg.find('\'', from);
        msg = msg.substr(0, msg.find(':')) + ": " + msg.substr(from, to == std::string::npos ? std::string::npos : to - from);
    }
    return msg.empty() ? "HDF5 error" : msg;
}

// HDF5 prints its whole error stack to stderr by default; grainca reports one line itself.
inline void quiet() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

class Handle {
  public:
    using Closer = herr_t (*)(hid_t);
    Handle() = default;
    Handle(hid_t id, Closer close, const std::string& what) : id_(id), close_(close) {
        if (id_ < 0) throw IoError(what + ": " + last_error());
    }
    Handle(const Handle&) = delete;
    Handle& operator=(const Handle&) = delete;
    Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
    Handle& operator=(Handle&& o) noexcept {
        if (this != &o) {
            reset();
            id_ = o.id_;
            close_ = o.close_;
            o.id_ = -1;
        }
        return *this;
    }
    ~Handle() { reset(); }
    hid_t get() const { return id_; }
    operator hid_t() const { return id_; }
    void reset() {
        // A dataset of a file being written is closed by the file's strong close
        // (WriteFile), after a checked flush: closing it here would write its cached
        // chunks with no way to report a failure (and HDF5 1.10 leaves a dataset whose
        // close failed half-freed, to crash at exit).
        if (id_ >= 0 && close_ && !(close_ == &H5Dclose && in_file_being_written(id_))) close_(id_);
        id_ = -1;
    }
    // Closes now and reports a failure (a file's close is where HDF5 flushes).
    void close(const std::string& what) {
        if (id_ < 0) return;
        const herr_t r = close_(id_);
        id_ = -1;
        if (r < 0) throw IoError(what + ": " + last_error());
    }

  private:
    static bool in_file_being_written(hid_t obj) {
        const hid_t f = H5Iget_file_id(obj);
        if (f < 0) {
            H5Eclear2(H5E_DEFAULT);
            return false;
        }
        unsigned intent = 0;
        const bool rw = H5Fget_intent(f, &intent) >= 0 && (intent & H5F_ACC_RDWR);
        H5Fclose(f);  // only drops the reference H5Iget_file_id took
        return rw;
    }
    hid_t id_ = -1;
    Closer close_ = nullptr;
};

inline void check(herr_t r, const std::string& what) {
    if (r < 0) throw IoError(what + ": " + last_error());
}

// A handle of a file being read: failing to get one is the file's fault (metadata that
// fails its checksum, say), bad input, so a FileError.
inline Handle opened(hid_t id, Handle::Closer close, const std::string& what) {
    if (id < 0) throw FileError(what + " cannot be read, damaged (" + last_error() + ")");
    return Handle(id, close, what);
}

template <class T>
hid_t native_type() {
    if constexpr (std::is_same_v<T, double>) return H5T_NATIVE_DOUBLE;
    else if constexpr (std::is_same_v<T, std::int64_t>) return H5T_NATIVE_INT64;
    else if constexpr (std::is_same_v<T, std::uint64_t>) return H5T_NATIVE_UINT64;
    else if constexpr (std::is_same_v<T, std::uint32_t>) return H5T_NATIVE_UINT32;
    else if constexpr (std::is_same_v<T, std::int8_t>) return H5T_NATIVE_INT8;
    else static_assert(sizeof(T) == 0, "unsupported element type");
}

inline Handle utf8_string_type() {
    Handle t(H5Tcopy(H5T_C_S1), H5Tclose, "string type");
    check(H5Tset_size(t, H5T_VARIABLE), "string type");
    check(H5Tset_cset(t, H5T_CSET_UTF8), "string type");
    return t;
}

// ---- writing -------------------------------------------------------------

// A file being written, that becomes a file only by commit(): everything HDF5 holds
// is flushed (checked), then the file is closed (checked). On any failure before that
// (an exception, a full disk) the file is abandoned: truncated to nothing (its disk
// space is free at once), unlinked, and left open in the library, never to be
// flushed or closed. HDF5 1.10 cannot close a file whose flush failed ("slist already
// enabled?"), and a failed close leaves the library holding a freed file that crashes
// it at exit, so the executable calls H5dont_atexit(). The descriptor stays open so
// that the inode number is not reused: HDF5 knows open files by (device, inode) and
// would refuse to create a new file that got it ("already open").
// So a failed write never crashes, never leaves a file that looks whole, and never
// holds disk space.
// Format: HDF5 1.10 (superblock v3, object headers v2, checksummed metadata), with
// up to 64 attributes kept in the object header, so that every attribute value but
// variable-length strings (in the unchecksummed global heap) is under a checksum.
class WriteFile {
  public:
    explicit WriteFile(const std::string& path) : path_(path) {
        Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, "cannot create " + path);
        check(H5Pset_fclose_degree(fapl, H5F_CLOSE_STRONG), "cannot create " + path);
        check(H5Pset_libver_bounds(fapl, H5F_LIBVER_V110, H5F_LIBVER_V110), "cannot create " + path);
        Handle fcpl(H5Pcreate(H5P_FILE_CREATE), H5Pclose, "cannot create " + path);
        check(H5Pset_attr_phase_change(fcpl, 64, 0), "cannot create " + path);
        check(H5Pset_obj_track_times(fcpl, false), "cannot create " + path);
        id_ = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
        if (id_ < 0) {
            const std::string why = last_error();
            std::remove(path.c_str());  // a temporary name: whatever was made of it is junk
            throw IoError("cannot create " + path + ": " + why);
        }
    }
    WriteFile(const WriteFile&) = delete;
    WriteFile& operator=(const WriteFile&) = delete;
    ~WriteFile() { abandon(); }
    hid_t get() const { return id_; }
    operator hid_t() const { return id_; }

    void commit() {
        if (H5Fflush(id_, H5F_SCOPE_LOCAL) < 0) throw IoError("cannot write " + path_ + ": " + last_error());
        const hid_t id = id_;
        id_ = -1;
        if (H5Fclose(id) < 0) throw IoError("cannot write " + path_ + ": " + last_error());
    }

    void abandon() noexcept {
        if (id_ < 0) return;
        void* handle = nullptr;
        if (H5Fget_vfd_handle(id_, H5P_DEFAULT, &handle) >= 0 && handle)
            (void)!::ftruncate(*static_cast<int*>(handle), 0);
        H5Eclear2(H5E_DEFAULT);
        id_ = -1;
        std::remove(path_.c_str());
    }

  private:
    std::string path_;
    hid_t id_ = -1;
};

inline void attr_string(hid_t obj, const std::string& name, const std::string& value) {
    Handle t = utf8_string_type();
    Handle sp(H5Screate(H5S_SCALAR), H5Sclose, "attribute " + name);
    Handle a(H5Acreate2(obj, name.c_str(), t, sp, H5P_DEFAULT, H5P_DEFAULT), H5Aclose, "attribute " + name);
    const char* p = value.c_str();
    check(H5Awrite(a, t, &p), "attribute " + name);
}

template <class T>
void attr_scalar(hid_t obj, const std::string& name, T value) {
    Handle sp(H5Screate(H5S_SCALAR), H5Sclose, "attribute " + name);
    Handle a(H5Acreate2(obj, name.c_str(), native_type<T>(), sp, H5P_DEFAULT, H5P_DEFAULT), H5Aclose,
             "attribute " + name);
    check(H5Awrite(a, native_type<T>(), &value), "attribute " + name);
}

// Every dataset is chunked and every chunk carries a Fletcher-32 checksum (HDF5's
// filter, which needs chunks): a damaged byte of data is an error on read, in h5py too.
struct Layout {
    std::vector<hsize_t> chunk;  // empty: chunks of up to 2^17 elements (default_chunk)
    bool compress = false;       // deflate (level 4) after byte shuffle
    bool checksum = true;        // fletcher32 per chunk (always on: kept for the call sites)
    bool unlimited_first = false;
    bool nan_fill = false;       // chunks never written read as NaN
};

// Chunks of at most 2^17 elements, filled from the last dimension (rows stay whole).
inline std::vector<hsize_t> default_chunk(const std::vector<hsize_t>& dims) {
    std::vector<hsize_t> c(dims.size(), 1);
    hsize_t budget = hsize_t(1) << 17;
    for (std::size_t k = dims.size(); k-- > 0;) {
        c[k] = std::max<hsize_t>(1, std::min(dims[k], budget));
        budget = std::max<hsize_t>(1, budget / c[k]);
    }
    return c;
}

// Creates and fills a dataset; data holds prod(dims) elements in C order.
template <class T>
Handle write_dataset(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims, const T* data,
                     const Layout& layout = {}) {
    std::vector<hsize_t> maxdims = dims;
    if (layout.unlimited_first) maxdims[0] = H5S_UNLIMITED;
    for (std::size_t k = 0; k < dims.size(); ++k)
        if (dims[k] == 0) maxdims[k] = H5S_UNLIMITED;  // a chunk of 1 must fit the dimension
    Handle sp(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), maxdims.data()), H5Sclose,
              "dataspace of " + name);
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "dataset " + name);
    // No modification times in object headers: the same run gives the same bytes.
    check(H5Pset_obj_track_times(dcpl, false), "dataset " + name);
    hsize_t n = 1;
    for (hsize_t d : dims) n *= d;
    {
        const std::vector<hsize_t> chunk = layout.chunk.empty() ? default_chunk(dims) : layout.chunk;
        check(H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data()), "chunks of " + name);
        if (layout.nan_fill) {
            const double nan = std::numeric_limits<double>::quiet_NaN();
            check(H5Pset_fill_value(dcpl, H5T_NATIVE_DOUBLE, &nan), "fill value of " + name);
        }
        check(H5Pset_fletcher32(dcpl), "checksum of " + name);
        if (layout.compress) {
            check(H5Pset_shuffle(dcpl), "shuffle of " + name);
            check(H5Pset_deflate(dcpl, 4), "compression of " + name);
        }
    }
    Handle ds(H5Dcreate2(loc, name.c_str(), native_type<T>(), sp, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose,
              "dataset " + name);
    if (n > 0 && data) check(H5Dwrite(ds, native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data), "writing " + name);
    return ds;
}

// A dataset of UTF-8 strings (variable length: netCDF-4's string type); values
// holds prod(dims) strings in C order.
inline Handle write_strings(hid_t loc, const std::string& name, const std::vector<hsize_t>& dims,
                            const std::vector<std::string>& values) {
    Handle t = utf8_string_type();
    Handle sp(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose, "dataspace of " + name);
    Handle dcpl(H5Pcreate(H5P_DATASET_CREATE), H5Pclose, "dataset " + name);
    check(H5Pset_obj_track_times(dcpl, false), "dataset " + name);
    Handle ds(H5Dcreate2(loc, name.c_str(), t, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT), H5Dclose, "dataset " + name);
    std::vector<const char*> p;
    for (const std::string& v : values) p.push_back(v.c_str());
    if (!p.empty()) check(H5Dwrite(ds, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, p.data()), "writing " + name);
    return ds;
}

// Writes one slab [first, first + 1) along dimension 0 of an existing dataset.
template <class T>
void write_slab(hid_t ds, hsize_t index, const std::vector<hsize_t>& dims, const T* data, const std::string& name) {
    Handle fs(H5Dget_space(ds), H5Sclose, "dataspace of " + name);
    std::vector<hsize_t> start(dims.size(), 0), count = dims;
    start[0] = index;
    count[0] = 1;
    check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr), "slab of " + name);
    Handle ms(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose, "slab of " + name);
    check(H5Dwrite(ds, native_type<T>(), ms, fs, H5P_DEFAULT, data), "writing " + name);
}

// Rows [first, first + count) of the last two dimensions (nz x nx) of a dataset whose
// leading indices are `lead` (none: a 2-D dataset; {k}: slab k of a 3-D one; {k, c}:
// station c of slab k of a 4-D one): a lattice written or read a block at a time.
inline std::pair<Handle, Handle> row_selection(hid_t ds, const std::vector<hsize_t>& lead, hsize_t first, hsize_t count,
                                               hsize_t nx, const std::string& name) {
    Handle fs(H5Dget_space(ds), H5Sclose, "dataspace of " + name);
    std::vector<hsize_t> start(lead), n(lead.size(), 1);
    start.push_back(first);
    start.push_back(0);
    n.push_back(count);
    n.push_back(nx);
    check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, start.data(), nullptr, n.data(), nullptr), "rows of " + name);
    Handle ms(H5Screate_simple(static_cast<int>(n.size()), n.data(), nullptr), H5Sclose, "rows of " + name);
    return {std::move(fs), std::move(ms)};
}
inline void write_rows(hid_t ds, const std::vector<hsize_t>& lead, hsize_t first, hsize_t count, hsize_t nx, const double* data,
                       const std::string& name) {
    auto [fs, ms] = row_selection(ds, lead, first, count, nx, name);
    check(H5Dwrite(ds, H5T_NATIVE_DOUBLE, ms, fs, H5P_DEFAULT, data), "writing " + name);
}
// False (and the HDF5 error left to last_error()) if the rows cannot be read.
inline bool read_rows(hid_t ds, const std::vector<hsize_t>& lead, hsize_t first, hsize_t count, hsize_t nx, double* data,
                      const std::string& name) {
    auto [fs, ms] = row_selection(ds, lead, first, count, nx, name);
    return H5Dread(ds, H5T_NATIVE_DOUBLE, ms, fs, H5P_DEFAULT, data) >= 0;
}

// Makes `scale` a netCDF dimension (named after the dataset) and attaches it to
// dimension `idx` of `var`.
inline void make_scale(hid_t scale, const std::string& name) { check(H5DSset_scale(scale, name.c_str()), "scale " + name); }
inline void attach(hid_t var, hid_t scale, unsigned idx, const std::string& what) {
    check(H5DSattach_scale(var, scale, idx), "attaching a dimension to " + what);
}

// ---- reading -------------------------------------------------------------

// HDF5's signature at offset 0, 512, 1024, ... (where a user block may put it).
inline bool has_hdf5_signature(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) return false;
    static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
    bool found = false;
    struct stat st;
    if (::fstat(fd, &st) == 0 && S_ISREG(st.st_mode))
        for (std::uint64_t at = 0; !found && at + 8 <= static_cast<std::uint64_t>(st.st_size); at = at ? at * 2 : 512) {
            unsigned char b[8];
            found = driver::pread_all(fd, b, 8, at) && std::equal(b, b + 8, sig);
        }
    ::close(fd);
    return found;
}

// Opens a file for reading through the checked driver (checked_driver.hpp), after the
// checks every reader makes: a regular, non-empty HDF5 file (a FIFO or a device would
// block or never end). Every problem is a FileError naming the file.
inline Handle open_for_reading(const std::string& path) {
    quiet();
    struct stat st;
    if (::stat(path.c_str(), &st) != 0) throw FileError(path + ": no such file");
    if (!S_ISREG(st.st_mode)) throw FileError(path + ": not a regular file");
    if (st.st_size == 0) throw FileError(path + ": empty file, not a grainca output file");
    Handle fapl(H5Pcreate(H5P_FILE_ACCESS), H5Pclose, "cannot open " + path);
    check(H5Pset_driver(fapl, driver::id(), nullptr), "cannot open " + path);
    const hid_t fid = H5Fopen(path.c_str(), H5F_ACC_RDONLY, fapl);
    if (fid < 0) {
        const std::string why = last_error();
        if (!has_hdf5_signature(path)) throw FileError(path + ": not an HDF5 file");
        throw FileError(path + ": cannot open the HDF5 file, truncated or corrupt (" + why + ")");
    }
    return Handle(fid, H5Fclose, path);
}

// Deflate never shrinks data by more than 1032 times.
constexpr double deflate_max_ratio = 1032;

// The bytes a dataset declares must fit the file before they are allocated: at most
// the file's size, or deflate_max_ratio times it when compressed. So a damaged or
// hostile extent (2^40 records in a file of kilobytes) is refused with one line
// instead of exhausting memory.
inline void check_declared_size(hid_t ds, hsize_t elements, const std::string& what) {
    Handle ft = opened(H5Dget_type(ds), H5Tclose, what);
    Handle dcpl = opened(H5Dget_create_plist(ds), H5Pclose, what);
    bool deflate = false;
    const int nf = H5Pget_nfilters(dcpl);
    for (int k = 0; k < nf; ++k) {
        unsigned flags = 0, cd[8];
        size_t ncd = 8;
        char name[16];
        deflate = deflate || H5Pget_filter2(dcpl, static_cast<unsigned>(k), &flags, &ncd, cd, sizeof name, name, nullptr) ==
                                 H5Z_FILTER_DEFLATE;
    }
    const hid_t fid = H5Iget_file_id(ds);
    hsize_t file_bytes = 0;
    const bool sized = fid >= 0 && H5Fget_filesize(fid, &file_bytes) >= 0;
    if (fid >= 0) H5Fclose(fid);
    if (!sized) throw FileError(what + ": cannot tell the file's size (" + last_error() + ")");
    const double declared = static_cast<double>(elements) * static_cast<double>(H5Tget_size(ft));
    if (declared > static_cast<double>(file_bytes) * (deflate ? deflate_max_ratio : 1.0))
        throw FileError(what + " declares " + std::to_string(elements) + " values (" + std::to_string(declared / 1e6) +
                        " MB), more than a file of " + std::to_string(file_bytes) + " bytes can hold (damaged or not grainca's)");
}

inline bool has_link(hid_t loc, const std::string& name) { return H5Lexists(loc, name.c_str(), H5P_DEFAULT) > 0; }
inline bool has_attr(hid_t obj, const std::string& name) { return H5Aexists(obj, name.c_str()) > 0; }

// Readers throw FileError with `where` (the file) in front: a bad file is bad input.
inline std::string read_attr_string(hid_t obj, const std::string& name, const std::string& where) {
    const htri_t e = H5Aexists(obj, name.c_str());
    if (e < 0) throw FileError(where + ": cannot read attribute " + name + ", damaged (" + last_error() + ")");
    if (e == 0) throw FileError(where + ": attribute " + name + " is missing");
    Handle a = opened(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose, where + ": attribute " + name);
    Handle ft = opened(H5Aget_type(a), H5Tclose, where + ": attribute " + name);
    Handle sp = opened(H5Aget_space(a), H5Sclose, where + ": attribute " + name);
    if (H5Tget_class(ft) != H5T_STRING || H5Tis_variable_str(ft) <= 0 || H5Sget_simple_extent_npoints(sp) != 1)
        throw FileError(where + ": attribute " + name + " is not a string");
    Handle t = utf8_string_type();
    char* p = nullptr;
    if (H5Aread(a, t, &p) < 0) throw FileError(where + ": cannot read attribute " + name + " (" + last_error() + ")");
    std::string s = p ? p : "";
    if (p) H5free_memory(p);
    return s;
}

// The values of a dataset of variable-length strings (a sweep index's names and errors).
inline std::vector<std::string> read_strings(hid_t ds, const std::string& what) {
    Handle sp = opened(H5Dget_space(ds), H5Sclose, what);
    const hssize_t n = H5Sget_simple_extent_npoints(sp);
    if (n < 0) throw FileError(what + " cannot be read, damaged (" + last_error() + ")");
    check_declared_size(ds, static_cast<hsize_t>(n), what);
    std::vector<char*> p(static_cast<std::size_t>(n), nullptr);
    Handle t = utf8_string_type();
    if (n > 0 && H5Dread(ds, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, p.data()) < 0)
        throw FileError(what + " cannot be read (" + last_error() + ")");
    std::vector<std::string> out;
    out.reserve(p.size());
    for (char* c : p) out.emplace_back(c ? c : "");
    if (n > 0) H5Dvlen_reclaim(t, sp, H5P_DEFAULT, p.data());
    return out;
}

// CRC-32 of every variable-length string of the root and of the objects linked from it
// (HDF5 keeps those values in its global heap, which has no checksum, while numbers and
// fixed-length strings sit in checksummed object headers and chunks): over
// "path\0name\0value\0" for each attribute, sorted by (path, name), the root's path "/";
// a dataset of strings (a sweep index's) counts as the attribute "" of its path whose
// value is its strings, each followed by "\0" but the last. grainca's files are flat,
// so these are all of their strings; a run's file has no string datasets.
inline std::uint32_t strings_crc32(hid_t file, const std::string& where) {
    std::vector<std::pair<std::string, std::string>> items;  // ("path\0name", value)
    auto collect = [&](hid_t obj, const std::string& path) {
        std::vector<std::string> names;
        auto on_attr = [](hid_t, const char* name, const H5A_info_t*, void* data) -> herr_t {
            static_cast<std::vector<std::string>*>(data)->emplace_back(name);
            return 0;
        };
        hsize_t idx = 0;
        if (H5Aiterate2(obj, H5_INDEX_NAME, H5_ITER_INC, &idx, on_attr, &names) < 0)
            throw FileError(where + ": cannot list the attributes of " + path + ", damaged (" + last_error() + ")");
        for (const std::string& n : names) {
            Handle a = opened(H5Aopen(obj, n.c_str(), H5P_DEFAULT), H5Aclose, where + ": attribute " + n);
            Handle t = opened(H5Aget_type(a), H5Tclose, where + ": attribute " + n);
            if (H5Tget_class(t) != H5T_STRING || H5Tis_variable_str(t) <= 0) continue;
            items.emplace_back(path + std::string(1, '\0') + n, read_attr_string(obj, n, where));
        }
    };
    collect(file, "/");
    H5G_info_t gi;
    if (H5Gget_info(file, &gi) < 0) throw FileError(where + ": cannot list its objects, damaged (" + last_error() + ")");
    for (hsize_t k = 0; k < gi.nlinks; ++k) {
        const ssize_t len = H5Lget_name_by_idx(file, ".", H5_INDEX_NAME, H5_ITER_INC, k, nullptr, 0, H5P_DEFAULT);
        if (len < 0) throw FileError(where + ": cannot list its objects, damaged (" + last_error() + ")");
        std::string name(static_cast<std::size_t>(len), '\0');
        H5Lget_name_by_idx(file, ".", H5_INDEX_NAME, H5_ITER_INC, k, &name[0], static_cast<std::size_t>(len) + 1,
                           H5P_DEFAULT);
        Handle o = opened(H5Oopen(file, name.c_str(), H5P_DEFAULT), H5Oclose, where + ": object " + name);
        collect(o, name);
        H5O_info_t oi;
        if (H5Oget_info(o, &oi) < 0) throw FileError(where + ": object " + name + " cannot be read, damaged (" + last_error() + ")");
        if (oi.type != H5O_TYPE_DATASET) continue;
        Handle t = opened(H5Dget_type(o), H5Tclose, where + ": dataset /" + name);
        if (H5Tget_class(t) != H5T_STRING || H5Tis_variable_str(t) <= 0) continue;
        std::string joined;
        const std::vector<std::string> values = read_strings(o, where + ": dataset /" + name);
        for (std::size_t j = 0; j < values.size(); ++j) joined += (j ? std::string(1, '\0') : std::string()) + values[j];
        items.emplace_back(name + std::string(1, '\0'), joined);
    }
    std::sort(items.begin(), items.end());
    std::string all;
    for (const auto& it : items) all += it.first + std::string(1, '\0') + it.second + std::string(1, '\0');
    return crc32(all);
}

// A file that carries strings_crc32 (run files since 0.2.0, sweep indexes written after
// grainca 0.2.0)
// must match it.
inline void check_strings_crc32(hid_t file, const std::string& where) {
    if (!has_attr(file, "strings_crc32")) return;
    std::uint32_t want = 0;
    Handle a = opened(H5Aopen(file, "strings_crc32", H5P_DEFAULT), H5Aclose, where + ": attribute strings_crc32");
    if (H5Aread(a, H5T_NATIVE_UINT32, &want) < 0)
        throw FileError(where + ": cannot read attribute strings_crc32 (" + last_error() + ")");
    if (strings_crc32(file, where) != want)
        throw FileError(where + ": its strings do not match their checksum strings_crc32 (the file is damaged)");
}

template <class T>
T read_attr_scalar(hid_t obj, const std::string& name, const std::string& where) {
    const htri_t e = H5Aexists(obj, name.c_str());
    if (e < 0) throw FileError(where + ": cannot read attribute " + name + ", damaged (" + last_error() + ")");
    if (e == 0) throw FileError(where + ": attribute " + name + " is missing");
    Handle a = opened(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose, where + ": attribute " + name);
    Handle ft = opened(H5Aget_type(a), H5Tclose, where + ": attribute " + name);
    Handle sp = opened(H5Aget_space(a), H5Sclose, where + ": attribute " + name);
    const H5T_class_t c = H5Tget_class(ft);
    const bool want_int = !std::is_same_v<T, double>;
    if ((want_int && c != H5T_INTEGER) || (!want_int && c != H5T_FLOAT) || H5Sget_simple_extent_npoints(sp) != 1)
        throw FileError(where + ": attribute " + name + " has the wrong type");
    T v{};
    if (H5Aread(a, native_type<T>(), &v) < 0)
        throw FileError(where + ": cannot read attribute " + name + " (" + last_error() + ")");
    return v;
}

// A dataset opened to be read whole or by slabs: its shape checked against `expect`
// (-1: any extent) and its element class against T's, its size against the file's.
struct DatasetToRead {
    Handle ds;
    std::vector<hsize_t> dims;
    hsize_t elements = 1;
};

template <class T>
DatasetToRead open_dataset(hid_t loc, const std::string& name, const std::vector<long long>& expect,
                              const std::string& where) {
    const std::string what = where + ": dataset /" + name;
    if (!has_link(loc, name)) throw FileError(what + " is missing");
    DatasetToRead d;
    d.ds = opened(H5Dopen2(loc, name.c_str(), H5P_DEFAULT), H5Dclose, what);
    Handle sp = opened(H5Dget_space(d.ds), H5Sclose, what);
    const int rank = H5Sget_simple_extent_ndims(sp);
    if (rank != static_cast<int>(expect.size()))
        throw FileError(what + " has " + std::to_string(rank) + " dimensions, expected " + std::to_string(expect.size()));
    d.dims.resize(static_cast<std::size_t>(rank));
    H5Sget_simple_extent_dims(sp, d.dims.data(), nullptr);
    std::string shape;
    double n = 1;
    for (int k = 0; k < rank; ++k) {
        n *= static_cast<double>(d.dims[k]);
        d.elements *= d.dims[k];
        shape += (k ? " x " : "") + std::to_string(d.dims[k]);
    }
    for (int k = 0; k < rank; ++k)
        if (expect[k] >= 0 && d.dims[k] != static_cast<hsize_t>(expect[k]))
            throw FileError(what + " is " + shape + ", which does not fit the scene");
    if (n > 0x1p62) throw FileError(what + " is " + shape + ": more values than any file holds");
    Handle ft = opened(H5Dget_type(d.ds), H5Tclose, what);
    const H5T_class_t c = H5Tget_class(ft);
    if ((std::is_same_v<T, double> && c != H5T_FLOAT) || (!std::is_same_v<T, double> && c != H5T_INTEGER))
        throw FileError(what + " has the wrong element type");
    check_declared_size(d.ds, d.elements, what);
    return d;
}

// Reads a whole dataset, checking its shape against `expect` (-1: any extent).
template <class T>
std::vector<T> read_dataset(hid_t loc, const std::string& name, const std::vector<long long>& expect,
                            const std::string& where, std::vector<hsize_t>* dims_out = nullptr) {
    const DatasetToRead d = open_dataset<T>(loc, name, expect, where);
    std::vector<T> out(static_cast<std::size_t>(d.elements));
    if (d.elements > 0 && H5Dread(d.ds, native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
        throw FileError(where + ": dataset /" + name + " cannot be read (" + last_error() + ")");
    if (dims_out) *dims_out = d.dims;
    return out;
}

// Reads a dataset a slab of its first dimension at a time (about 1 MiB each) and
// compares it with `expect` (its values in C order), without a copy of it in memory:
// false if they differ. A read that fails (a checksum) is a FileError.
template <class T>
bool dataset_equals(hid_t loc, const std::string& name, const std::vector<long long>& shape, const std::vector<T>& expect,
                    const std::string& where) {
    const DatasetToRead d = open_dataset<T>(loc, name, shape, where);
    if (d.elements != expect.size()) return false;
    if (d.elements == 0) return true;
    hsize_t row = 1;  // values per index of the first dimension
    for (std::size_t k = 1; k < d.dims.size(); ++k) row *= d.dims[k];
    const hsize_t per_slab = std::max<hsize_t>(1, (hsize_t(1) << 17) / std::max<hsize_t>(row, 1));
    std::vector<T> buf(static_cast<std::size_t>(std::min(per_slab, d.dims[0]) * row));
    Handle fs = opened(H5Dget_space(d.ds), H5Sclose, where + ": dataset /" + name);
    for (hsize_t first = 0; first < d.dims[0]; first += per_slab) {
        std::vector<hsize_t> start(d.dims.size(), 0), count = d.dims;
        start[0] = first;
        count[0] = std::min(per_slab, d.dims[0] - first);
        check(H5Sselect_hyperslab(fs, H5S_SELECT_SET, start.data(), nullptr, count.data(), nullptr), "slab of " + name);
        Handle ms(H5Screate_simple(static_cast<int>(count.size()), count.data(), nullptr), H5Sclose, "slab of " + name);
        if (H5Dread(d.ds, native_type<T>(), ms, fs, H5P_DEFAULT, buf.data()) < 0)
            throw FileError(where + ": dataset /" + name + " cannot be read (" + last_error() + ")");
        const std::size_t n = static_cast<std::size_t>(count[0] * row);
        if (!std::equal(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(n), expect.begin() + static_cast<std::ptrdiff_t>(first * row)))
            return false;
    }
    return true;
}

}  // namespace h5
}  // namespace grainca::io
