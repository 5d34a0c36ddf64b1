// The file driver every grainca reader opens HDF5 files with: POSIX reads, as HDF5's
// default (sec2) driver makes them, plus one check HDF5 1.10 does not make.
//
// A variable-length string is kept in a global heap collection ("GCOL"), the one piece
// of metadata in HDF5 1.10's format without a checksum. HDF5 1.10.8 trusts every size
// in a collection: a damaged object size sends its reader past the collection's end (a
// segmentation fault, or garbage), and a damaged free-space size makes it loop for
// ever. HDF5 2.0 (h5py's) refuses such collections. So this driver reads every
// collection HDF5 asks for whole, before HDF5 parses it, and refuses one that is not
// well formed: its size within the file, every object within it, each object index
// once, and the free space (index 0) exactly the rest. HDF5 then fails the read
// cleanly ("... the global heap collection at byte N is damaged: ..."), and a reader
// reports the file as damaged: the same files that Python (HDF5 2.0) refuses.
// The strings' bytes themselves are covered by strings_crc32 (hdf5.hpp).
//
// A collection is recognised by the read HDF5 makes of it: its first read starts at
// the collection with the signature "GCOL" and version 1 and is 4096 bytes long (or
// runs to the end of the file's allocation). HDF5 reads collections as raw data, so
// such a read of a dataset's chunk would be checked too; a chunk grainca writes is
// compressed (zlib's header never reads "GCOL") or 4 bytes over a multiple of 8 (its
// Fletcher-32 checksum), never 4096 bytes.
#pragma once

#include <hdf5.h>

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

namespace grainca::io::h5 {

namespace driver {

inline std::uint64_t le(const unsigned char* p, int bytes) {
    std::uint64_t v = 0;
    for (int k = bytes - 1; k >= 0; --k) v = (v << 8) | p[k];
    return v;
}

inline bool pread_all(int fd, unsigned char* buf, std::size_t size, std::uint64_t at) {
    while (size > 0) {
        const ssize_t n = ::pread(fd, buf, size, static_cast<off_t>(at));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) return false;
        buf += n;
        at += static_cast<std::uint64_t>(n);
        size -= static_cast<std::size_t>(n);
    }
    return true;
}

constexpr std::uint64_t collection_header = 16;  // "GCOL", version, 3 reserved, size (8 bytes)
constexpr std::uint64_t object_header = 16;      // index (2), references (2), reserved (4), size (8)
constexpr std::uint64_t min_collection = 4096;   // HDF5's H5HG_MINSIZE, and its first read

// What is wrong with the global heap collection of `size` bytes `c` ("" if nothing):
// the file format's rules (offsets and lengths of 8 bytes, as grainca's files have).
inline std::string collection_problem(const unsigned char* c, std::uint64_t size) {
    std::vector<bool> seen(65536, false);
    std::uint64_t p = collection_header;
    while (p < size) {
        if (size - p < object_header) break;  // too little left for an object: free space
        const unsigned idx = static_cast<unsigned>(le(c + p, 2));
        const std::uint64_t n = le(c + p + 8, 8);
        if (idx == 0) {  // the free space: the rest of the collection, header included
            if (n != size - p) return "its free space is " + std::to_string(n) + " bytes, not the " +
                                      std::to_string(size - p) + " left";
            break;
        }
        if (n > size || object_header + ((n + 7) & ~std::uint64_t(7)) > size - p)
            return "object " + std::to_string(idx) + " (" + std::to_string(n) + " bytes) runs past its end";
        if (seen[idx]) return "object " + std::to_string(idx) + " appears twice";
        seen[idx] = true;
        p += object_header + ((n + 7) & ~std::uint64_t(7));
    }
    return "";
}

struct File {
    H5FD_t pub;  // first: HDF5 sees an H5FD_t
    int fd;
    haddr_t eoa, eof;
    dev_t dev;
    ino_t ino;
};

inline herr_t fail(H5E_major_t major, H5E_minor_t minor, const std::string& what) {
    H5Epush2(H5E_DEFAULT, __FILE__, "grainca checked read", __LINE__, H5E_ERR_CLS, major, minor, "%s", what.c_str());
    return -1;
}

// A read of a collection's start: the collection checked whole before HDF5 sees it.
inline herr_t check_collection(const File& f, haddr_t addr, std::size_t size, const unsigned char* buf) {
    if (size < collection_header || std::memcmp(buf, "GCOL\x01", 5) != 0) return 0;
    const std::uint64_t total = le(buf + 8, 8);
    const bool first_read = size == min_collection || addr + size == f.eoa || size >= total;
    if (!first_read) return 0;
    const std::string at = "the global heap collection at byte " + std::to_string(addr) + " is damaged: ";
    if (total < min_collection || addr > f.eof || total > f.eof - addr)
        return fail(H5E_HEAP, H5E_BADVALUE, at + "its size (" + std::to_string(total) + " bytes) does not fit the file");
    std::vector<unsigned char> whole(static_cast<std::size_t>(total));
    if (!pread_all(f.fd, whole.data(), whole.size(), addr))
        return fail(H5E_IO, H5E_READERROR, "cannot read the global heap collection at byte " + std::to_string(addr));
    const std::string problem = collection_problem(whole.data(), total);
    return problem.empty() ? 0 : fail(H5E_HEAP, H5E_BADVALUE, at + problem);
}

inline H5FD_t* open(const char* name, unsigned flags, hid_t, haddr_t) {
    if (flags & (H5F_ACC_RDWR | H5F_ACC_TRUNC | H5F_ACC_CREAT | H5F_ACC_EXCL)) {
        fail(H5E_VFL, H5E_CANTOPENFILE, "grainca's checked driver only reads");
        return nullptr;
    }
    // O_NONBLOCK: a FIFO put in the file's place opens at once and is refused below.
    const int fd = ::open(name, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        fail(H5E_FILE, H5E_CANTOPENFILE, std::string("cannot open: ") + std::strerror(errno));
        return nullptr;
    }
    struct stat st;
    if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        ::close(fd);
        fail(H5E_FILE, H5E_CANTOPENFILE, "not a regular file");
        return nullptr;
    }
    File* f = new File{};
    f->fd = fd;
    f->eof = static_cast<haddr_t>(st.st_size);
    f->dev = st.st_dev;
    f->ino = st.st_ino;
    return &f->pub;
}

inline File& self(H5FD_t* f) { return *reinterpret_cast<File*>(f); }
inline const File& self(const H5FD_t* f) { return *reinterpret_cast<const File*>(f); }

inline herr_t close(H5FD_t* f) {
    ::close(self(f).fd);
    delete reinterpret_cast<File*>(f);
    return 0;
}
inline int cmp(const H5FD_t* a, const H5FD_t* b) {
    const File &x = self(a), &y = self(b);
    if (x.dev != y.dev) return x.dev < y.dev ? -1 : 1;
    if (x.ino != y.ino) return x.ino < y.ino ? -1 : 1;
    return 0;
}
inline herr_t query(const H5FD_t*, unsigned long* flags) {
    if (flags)
        *flags = H5FD_FEAT_AGGREGATE_METADATA | H5FD_FEAT_ACCUMULATE_METADATA | H5FD_FEAT_DATA_SIEVE |
                 H5FD_FEAT_AGGREGATE_SMALLDATA | H5FD_FEAT_POSIX_COMPAT_HANDLE;
    return 0;
}
inline haddr_t get_eoa(const H5FD_t* f, H5FD_mem_t) { return self(f).eoa; }
inline herr_t set_eoa(H5FD_t* f, H5FD_mem_t, haddr_t addr) {
    self(f).eoa = addr;
    return 0;
}
inline haddr_t get_eof(const H5FD_t* f, H5FD_mem_t) { return self(f).eof; }
inline herr_t get_handle(H5FD_t* f, hid_t, void** handle) {
    *handle = &self(f).fd;
    return 0;
}
// As sec2: bytes past the end of the file read as zeros.
inline herr_t read(H5FD_t* file, H5FD_mem_t type, hid_t, haddr_t addr, size_t size, void* buffer) {
    const File& f = self(file);
    auto* buf = static_cast<unsigned char*>(buffer);
    if (addr + size < addr) return fail(H5E_IO, H5E_OVERFLOW, "a read past the largest address");
    const std::size_t in_file = addr >= f.eof ? 0 : static_cast<std::size_t>(std::min<haddr_t>(size, f.eof - addr));
    if (in_file > 0 && !pread_all(f.fd, buf, in_file, addr))
        return fail(H5E_IO, H5E_READERROR, std::string("read failed: ") + std::strerror(errno ? errno : EIO));
    std::memset(buf + in_file, 0, size - in_file);
    if (type == H5FD_MEM_DRAW || type == H5FD_MEM_GHEAP) return check_collection(f, addr, size, buf);
    return 0;
}
inline herr_t write(H5FD_t*, H5FD_mem_t, hid_t, haddr_t, size_t, const void*) {
    return fail(H5E_VFL, H5E_WRITEERROR, "grainca's checked driver only reads");
}
inline herr_t truncate(H5FD_t*, hid_t, hbool_t) { return 0; }  // nothing was written

// Registered once per process (HDF5 keeps drivers by id); a constant from then on.
inline hid_t id() {
    static const hid_t registered = [] {
        static H5FD_class_t c{};
        c.name = "grainca_checked_read";
        c.maxaddr = (haddr_t(1) << 62) - 1;
        c.fc_degree = H5F_CLOSE_WEAK;
        c.open = &open;
        c.close = &close;
        c.cmp = &cmp;
        c.query = &query;
        c.get_eoa = &get_eoa;
        c.set_eoa = &set_eoa;
        c.get_eof = &get_eof;
        c.get_handle = &get_handle;
        c.read = &read;
        c.write = &write;
        c.truncate = &truncate;
        const H5FD_mem_t map[] = H5FD_FLMAP_DICHOTOMY;
        std::memcpy(c.fl_map, map, sizeof map);
#ifdef H5FD_CLASS_VERSION
        c.version = H5FD_CLASS_VERSION;
        c.value = 0x6A1C;  // in the range HDF5 leaves to applications' drivers (256..65535)
#endif
        return H5FDregister(&c);
    }();
    return registered;
}

}  // namespace driver

}  // namespace grainca::io::h5
