// grainca::build_commit() (grainca/build_commit.hpp): the commit the build generated
// into grainca_build_commit.hpp (cmake/build_commit.cmake).
#include <grainca/build_commit.hpp>

#include <grainca_build_commit.hpp>

namespace grainca {
const char* build_commit() { return GRAINCA_BUILD_COMMIT; }
}  // namespace grainca
