#pragma once

#define GRAINCA_VERSION_MAJOR 0
#define GRAINCA_VERSION_MINOR 2
#define GRAINCA_VERSION_PATCH 0

namespace grainca {
inline const char* version() { return "0.3.0"; }
}  // namespace grainca
