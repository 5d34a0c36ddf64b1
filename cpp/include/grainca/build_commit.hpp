#pragma once

// The git commit the executable or the Python module was built from, as
// cmake/build_commit.cmake found it at build time: a full hash, with "-dirty" when
// the engine's tracked files differed from it, or "unknown" outside a git checkout.
// Defined in cpp/build_commit.cpp, which only those two targets compile: a new commit
// then recompiles one line, not the engine.
namespace grainca {
const char* build_commit();
}  // namespace grainca
