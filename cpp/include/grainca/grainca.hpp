// grainca: a cellular automaton for comminution, segregation and remixing in
// granular flows (after Marks & Einav). Include this header for everything.
#pragma once

#include "comminution.hpp"
#include "rule.hpp"
#include "rules.hpp"
#include "cycles.hpp"
#include "flow/channel.hpp"
#include "initial.hpp"
#include "lattice.hpp"
#include "mixing.hpp"
#include "params.hpp"
#include "random.hpp"
#include "scene.hpp"
#include "segregation.hpp"
#include "simulation.hpp"
#include "version.hpp"
