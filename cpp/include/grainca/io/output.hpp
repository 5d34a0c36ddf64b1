// The output file and everything about it, by concern (docs/output.md):
//   format.hpp         file names and versions, snapshot file names
//   grading.hpp        size bins and the grading of rows
//   series.hpp         the time series (Series) and a file in memory (RunFile)
//   scene_compare.hpp  scene differences and the canonical-form check
//   consistency.hpp    a file's content checked against itself
//   blocks.hpp         block I/O of lattices (LatticeReader)
//   run_file.hpp       writing and reading run files and snapshot files
#pragma once

#include "blocks.hpp"
#include "consistency.hpp"
#include "format.hpp"
#include "grading.hpp"
#include "run_file.hpp"
#include "scene_compare.hpp"
#include "series.hpp"
