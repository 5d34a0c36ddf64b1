// The errors of file I/O, apart from HDF5 (consistency.hpp throws them without it).
#pragma once

#include <stdexcept>

namespace grainca::io {

// A file that cannot be read as what it claims to be: bad input (exit code 2).
struct FileError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// A failure to write or to sync: the environment, not the input (exit code 1).
struct IoError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

}  // namespace grainca::io
